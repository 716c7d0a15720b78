/*
 * mc_bsp_app.c -- the bench firmware (mc_fw.c, unchanged) on the MPS2 AN385: the HAL of
 * mc_fw_hal.h on the CMSDK UART and SysTick, the flash seam on the PSRAM region, the
 * ideal-current plant inside the image, and the main loop.
 *
 * One control step per SysTick wake at the velocity-loop rate: a loop that never sleeps
 * starves QEMU's UART model (it moves a byte per pass of QEMU's main loop).  Ticks that came
 * while a step was late are counted (mc_bsp_missed), not run: the board's time is
 * steps / rate, never the host's clock, so a loaded host slows the board down but does not
 * change what it computes.  Plant state and step count live in no-init RAM: a reset (the
 * reset command) restarts the firmware while the rotor turns on, as on the host board.
 */
#include <stdint.h>

#include "mc_bsp.h"
#include "mc_fw.h"
#include "mc_fw_hal.h"
#include "mc_plant_ideal.h"
#include "mc_plant_ideal_params.h"

/* XCP PGM's addresses are the flash region as this board maps it (mc_xcp.h) */
typedef char mc_bsp_xcp_pgm_base[(MC_BSP_FLASH_BASE == MC_XCP_PGM_BASE) ? 1 : -1];

#define MC_BSP_RX_RING 2048u /* powers of two */
#define MC_BSP_TX_RING 8192u
#define MC_BSP_KEEP_MAGIC UINT32_C(0x5045454B) /* "KEEP" */

typedef struct {
    uint32_t magic, spec_hash32;
    uint64_t steps; /**< velocity periods since power-on: the board's clock */
    mc_plant_ideal_t plant;
} mc_bsp_keep_t;

static mc_bsp_keep_t mc_bsp_keep __attribute__((section(".noinit")));

static mc_fw_t mc_bsp_fw;
static mc_boot_t mc_bsp_boot_state;
static mc_boot_flash_t mc_bsp_flash;
static volatile uint32_t mc_bsp_ticks;
static volatile uint32_t mc_bsp_rx_head;
static volatile uint32_t mc_bsp_rx_tail; /* read by the RX interrupt (room), written by the main loop */
static mc_proto_byte_t mc_bsp_rx[MC_BSP_RX_RING];
static uint32_t mc_bsp_tx_head, mc_bsp_tx_tail;
static mc_proto_byte_t mc_bsp_tx[MC_BSP_TX_RING];
static uint32_t mc_bsp_reset_pending;
/* counters a debugger reads (no protocol field carries them) */
volatile uint32_t mc_bsp_missed, mc_bsp_rx_overflows, mc_bsp_tx_overflows, mc_bsp_can_dropped;

/* --- HAL (mc_fw_hal.h) ------------------------------------------------------------------ */

uint32_t mc_fw_hal_uart_tx(void *hal, const mc_proto_byte_t *d, uint32_t n)
{
    uint32_t i;
    (void)hal;
    if (n > MC_BSP_TX_RING - (mc_bsp_tx_head - mc_bsp_tx_tail)) {
        mc_bsp_tx_overflows++; /* the whole frame, never part of one */
        return 0;
    }
    for (i = 0; i < n; i++) {
        mc_bsp_tx[mc_bsp_tx_head++ % MC_BSP_TX_RING] = d[i];
    }
    return 1u;
}

uint32_t mc_fw_hal_can_tx(void *hal, uint32_t id, const mc_proto_byte_t *d, uint32_t dlc)
{
    (void)hal;
    (void)id;
    (void)d;
    (void)dlc;
    mc_bsp_can_dropped++; /* no CAN controller on this machine */
    return 1u;            /* discarded, not lost to a full queue */
}

uint64_t mc_fw_hal_time_us(void *hal)
{
    (void)hal;
    return mc_bsp_keep.steps * UINT64_C(1000000) / MC_PLANT_SAMPLE_HZ; /* as hil/emulator.py's t_us */
}

void mc_fw_hal_reset(void *hal)
{
    (void)hal;
    mc_bsp_reset_pending = 1u;
}

/* --- interrupts ------------------------------------------------------------------------- */

void mc_bsp_systick_handler(void)
{
    mc_bsp_ticks++;
}

void mc_bsp_uart0_rx_handler(void)
{
    /* clear first, then take every byte there is: a byte that lands after the last read
     * raises the interrupt again (cleared after the reads, it would hold RXFULL with no
     * interrupt pending -- and the UART, which holds one byte, would take no more) */
    MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_INT) = 2u;
    while (MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_STATE) & MC_BSP_UART_RXFULL) {
        mc_proto_byte_t b = (mc_proto_byte_t)(MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_DATA) & 0xFFu);
        uint32_t h = mc_bsp_rx_head;
        if (h - mc_bsp_rx_tail < MC_BSP_RX_RING) {
            mc_bsp_rx[h % MC_BSP_RX_RING] = b;
            mc_bsp_rx_head = h + 1u;
        } else {
            mc_bsp_rx_overflows++;
        }
    }
}

void mc_bsp_uart0_tx_handler(void)
{
    MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_INT) = 1u; /* the main loop refills */
}

/* --- main loop -------------------------------------------------------------------------- */

static void mc_bsp_tx_pump(void)
{
    uint32_t ctrl = MC_BSP_UART_TX_EN | MC_BSP_UART_RX_EN | MC_BSP_UART_RX_INT;
    while (mc_bsp_tx_tail != mc_bsp_tx_head && !(MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_STATE) & MC_BSP_UART_TXFULL)) {
        MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_DATA) = mc_bsp_tx[mc_bsp_tx_tail++ % MC_BSP_TX_RING];
    }
    /* the TX interrupt only while bytes wait for room (not one interrupt per byte sent) */
    MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_CTRL) = mc_bsp_tx_tail != mc_bsp_tx_head ? ctrl | MC_BSP_UART_TX_INT : ctrl;
}

static void mc_bsp_step(void)
{
    /* the plant moves axis 0 (the protocol's axis); any other axis of the build sees rest */
    int64_t theta[MC_AXES] = { 0 }, omega[MC_AXES] = { 0 }, i_q[MC_AXES] = { 0 }, iq_ref[MC_AXES];
    mc_plant_ideal_codes(&mc_bsp_keep.plant, &theta[0], &omega[0], &i_q[0]);
    mc_fw_control_step(&mc_bsp_fw, theta, omega, i_q, iq_ref);
    mc_plant_ideal_step(&mc_bsp_keep.plant, iq_ref[0]);
    mc_bsp_keep.steps++;
}

static void mc_bsp_rx_drain(void)
{
    while (mc_bsp_rx_tail != mc_bsp_rx_head) {
        uint32_t t = mc_bsp_rx_tail % MC_BSP_RX_RING, h = mc_bsp_rx_head % MC_BSP_RX_RING;
        uint32_t n = h > t ? h - t : MC_BSP_RX_RING - t; /* the contiguous part */
        mc_fw_rx_uart(&mc_bsp_fw, &mc_bsp_rx[t], n);
        mc_bsp_rx_tail += n;
    }
}

void mc_bsp_main(void)
{
    uint32_t booted = MC_BSP_BOOT_INFO->magic == MC_BSP_BOOT_INFO_MAGIC ? MC_BSP_BOOT_INFO->bank : MC_BOOT_NO_BANK;
    if (mc_bsp_keep.magic != MC_BSP_KEEP_MAGIC || mc_bsp_keep.spec_hash32 != MC_PLANT_SPEC_HASH32) {
        mc_bsp_keep.magic = MC_BSP_KEEP_MAGIC;
        mc_bsp_keep.spec_hash32 = MC_PLANT_SPEC_HASH32;
        mc_bsp_keep.steps = 0;
        mc_plant_ideal_init(&mc_bsp_keep.plant);
    }
    mc_plant_ideal_power_cut(&mc_bsp_keep.plant); /* the rotor kept, its current not */
    mc_fw_init(&mc_bsp_fw, 0, MC_PROTO_NODE_DEFAULT, MC_PLANT_SAMPLE_HZ);
    mc_bsp_flash_ops(&mc_bsp_flash);
    mc_boot_init(&mc_bsp_boot_state, &mc_bsp_flash, MC_BSP_TARGET);
    if (booted != mc_bsp_boot_state.run_bank) {
        /* the boot stage passed over a bank it would not start: what runs is what it booted
         * (the next staging bank is the other one, as mc_boot_init chooses) */
        mc_bsp_boot_state.run_bank = booted;
        mc_bsp_boot_state.next_bank = booted;
        mc_bsp_boot_state.stage = booted == 0u ? 1u : 0u;
    }
    mc_fw_attach_boot(&mc_bsp_fw, &mc_bsp_boot_state);

    MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_BAUDDIV) = MC_BSP_SYSCLK_HZ / 921600u;
    MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_CTRL) = MC_BSP_UART_TX_EN | MC_BSP_UART_RX_EN | MC_BSP_UART_RX_INT;
    MC_BSP_REG(MC_BSP_NVIC_ISER0) = (1u << MC_BSP_IRQ_UART0_RX) | (1u << MC_BSP_IRQ_UART0_TX);
    MC_BSP_REG(MC_BSP_SYST_RVR) = MC_BSP_SYSCLK_HZ / MC_PLANT_SAMPLE_HZ - 1u;
    MC_BSP_REG(MC_BSP_SYST_CVR) = 0u;
    MC_BSP_REG(MC_BSP_SYST_CSR) = 7u; /* processor clock, interrupt, enable */

    for (;;) {
        uint32_t ticks;
        __asm__ volatile("cpsid i" ::: "memory");
        if (mc_bsp_ticks == 0u && mc_bsp_rx_head == mc_bsp_rx_tail &&
            (mc_bsp_tx_tail == mc_bsp_tx_head || (MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_STATE) & MC_BSP_UART_TXFULL))) {
            __asm__ volatile("wfi"); /* a pending interrupt wakes it, taken after cpsie */
        }
        ticks = mc_bsp_ticks;
        mc_bsp_ticks = 0u;
        __asm__ volatile("cpsie i" ::: "memory");
        mc_bsp_rx_drain();
        if (ticks > 0u) {
            mc_bsp_missed += ticks - 1u;
            mc_bsp_step();
        }
        mc_bsp_tx_pump();
        if (mc_bsp_reset_pending && mc_bsp_tx_tail == mc_bsp_tx_head &&
            !(MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_STATE) & MC_BSP_UART_TXFULL)) {
            MC_BSP_REG(MC_BSP_SCB_AIRCR) = MC_BSP_AIRCR_SYSRESETREQ; /* the answer is out: reset */
            for (;;) {
            }
        }
    }
}
