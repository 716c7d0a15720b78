/*
 * mc_bsp_count.c -- the DSP budget on target code: instructions of mc_fw_control_step per
 * velocity period (all MC_AXES axes), for each controller, during a velocity step of every axis,
 * each with its own plant of the image (mc_plant_ideal.c).  Run under QEMU with -icount shift=0 (one instruction = 1 ns of virtual
 * time): SysTick on the 25 MHz processor clock then counts one tick per 40 instructions, read
 * around each step and averaged over MC_BSP_COUNT_STEPS steps (the reading's own cost, from
 * an empty bracket, subtracted).  Prints one line per controller on UART0 and "end"
 * (hil/qemu_m3.py count_instructions reads them).  Linked with mc_bsp_app.ld in place of
 * mc_bsp_app.c; not an image that is flashed.
 */
#include <stdint.h>

#include "mc_bsp.h"
#include "mc_fw.h"
#include "mc_fw_hal.h"
#include "mc_plant_ideal.h"
#include "mc_plant_ideal_params.h"

#ifndef MC_BSP_COUNT_STEPS
#define MC_BSP_COUNT_STEPS 2000u
#endif
/* the motion of every axis: a velocity step (MC_FW_MODE_VELOCITY, target in MC_FMT_OMEGA) or a
 * position step (MC_FW_MODE_POSITION, target in MC_FMT_POSITION: the position PI runs too) */
#ifndef MC_BSP_COUNT_MODE
#define MC_BSP_COUNT_MODE MC_FW_MODE_VELOCITY
#endif

static mc_fw_t mc_bsp_count_fw;
static uint64_t mc_bsp_count_steps;

/* mc_fw_hal_uart_tx, mc_fw_hal_can_tx: dsp_c/bsp/mc_fw_hal_mute.c (no link) */

uint64_t mc_fw_hal_time_us(void *hal)
{
    (void)hal;
    return mc_bsp_count_steps * UINT64_C(1000000) / MC_PLANT_SAMPLE_HZ;
}

void mc_fw_hal_reset(void *hal)
{
    (void)hal;
}

static void mc_bsp_putc(char c)
{
    while (MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_STATE) & MC_BSP_UART_TXFULL) {
    }
    MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_DATA) = (uint32_t)(unsigned char)c;
}

static void mc_bsp_puts(const char *s)
{
    while (*s) {
        mc_bsp_putc(*s++);
    }
}

static void mc_bsp_putu(uint64_t v)
{
    char buf[24];
    uint32_t n = 0;
    do {
        buf[n++] = (char)('0' + (int)(v % 10u));
        v /= 10u;
    } while (v != 0u);
    while (n > 0u) {
        mc_bsp_putc(buf[--n]);
    }
}

static uint32_t mc_bsp_ticks_between(uint32_t before, uint32_t after)
{
    return (before - after) & 0xFFFFFFu; /* a 24-bit down counter */
}

void mc_bsp_main(void)
{
    static const char *const names[3] = {"rcsmc", "csmc", "pi"};
    uint32_t c, k;
    MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_BAUDDIV) = MC_BSP_SYSCLK_HZ / 921600u;
    MC_BSP_REG(MC_BSP_UART0 + MC_BSP_UART_CTRL) = MC_BSP_UART_TX_EN;
    MC_BSP_REG(MC_BSP_SYST_RVR) = 0xFFFFFFu;
    MC_BSP_REG(MC_BSP_SYST_CVR) = 0u;
    MC_BSP_REG(MC_BSP_SYST_CSR) = 5u; /* processor clock, enabled, no interrupt */
    for (c = 0; c < 3u; c++) {
        mc_plant_ideal_t plant[MC_AXES]; /* every axis its own plant, every axis moving */
        uint64_t ticks = 0, empty = 0;
        uint32_t lo = 0xFFFFFFFFu, hi = 0, a;
        mc_bsp_count_steps = 0;
        mc_fw_init(&mc_bsp_count_fw, 0, MC_PROTO_NODE_DEFAULT, MC_PLANT_SAMPLE_HZ);
        for (a = 0; a < MC_AXES; a++) {
            mc_plant_ideal_init(&plant[a]);
            (void)mc_fw_motion_start(&mc_bsp_count_fw, a, MC_BSP_COUNT_MODE, c, MC_BSP_COUNT_TARGET);
        }
        for (k = 0; k < MC_BSP_COUNT_STEPS; k++) {
            int64_t theta[MC_AXES], omega[MC_AXES], i_q[MC_AXES], iq_ref[MC_AXES];
            uint32_t t0, t1, t2, d;
            for (a = 0; a < MC_AXES; a++) {
                mc_plant_ideal_codes(&plant[a], &theta[a], &omega[a], &i_q[a]);
            }
            t0 = MC_BSP_REG(MC_BSP_SYST_CVR);
            t1 = MC_BSP_REG(MC_BSP_SYST_CVR);
            mc_fw_control_step(&mc_bsp_count_fw, theta, omega, i_q, iq_ref);
            t2 = MC_BSP_REG(MC_BSP_SYST_CVR);
            for (a = 0; a < MC_AXES; a++) {
                mc_plant_ideal_step(&plant[a], iq_ref[a]);
            }
            mc_bsp_count_steps++;
            d = mc_bsp_ticks_between(t1, t2);
            ticks += d;
            empty += mc_bsp_ticks_between(t0, t1);
            lo = d < lo ? d : lo;
            hi = d > hi ? d : hi;
        }
        /* ticks of 40 instructions, summed; the host divides */
        mc_bsp_puts(names[c]);
        mc_bsp_puts(" steps ");
        mc_bsp_putu(MC_BSP_COUNT_STEPS);
        mc_bsp_puts(" ticks ");
        mc_bsp_putu(ticks);
        mc_bsp_puts(" empty ");
        mc_bsp_putu(empty);
        mc_bsp_puts(" min ");
        mc_bsp_putu(lo);
        mc_bsp_puts(" max ");
        mc_bsp_putu(hi);
        mc_bsp_puts("\n");
    }
    mc_bsp_puts("end\n");
    for (;;) {
        __asm__ volatile("wfi");
    }
}
