/*
 * mc_bsp.h -- board support of the bench firmware on a Cortex-M3: the Arm MPS2 AN385 FPGA
 * image (qemu-system-arm -M mps2-an385), the reference machine of the `qemu-m3` target.
 *
 * Memory map (the AN385's, as QEMU models it):
 *   0x00000000  4 MiB SSRAM1 (code)  boot stage at 0 (MC_BSP_BOOT_BYTES), the application is
 *               executed from MC_BSP_APP_BASE, copied there from its flash bank at boot
 *   0x20000000  4 MiB SSRAM2/3 (data) .data/.bss/stack of the boot stage and the application;
 *               its top MC_BSP_NOINIT_BYTES survive a reset (the plant: the rotor turns on)
 *   0x21000000 16 MiB PSRAM          the flash region of mc_boot.c (MC_BOOT_FLASH_BYTES at its
 *               start); QEMU maps a shared memory-backend file here, so it persists across
 *               QEMU runs and a SIGKILL (hil/qemu_m3.py)
 *   0x40004000  CMSDK APB UART0      the RS485 link (QEMU: a socket chardev)
 * No CAN controller: QEMU's Cortex-M machines have none (mc_fw_hal_can_tx drops frames).
 *
 * Application image = the raw binary from MC_BSP_APP_BASE (its vector table first).  The
 * boot stage runs only an image whose vector table carries MC_BSP_IMAGE_MAGIC and this
 * board's id in the reserved words 7 and 8, a stack inside the data RAM and a reset
 * vector inside the image (a committed image of another program never gets the CPU).
 */
#ifndef MC_BSP_H
#define MC_BSP_H

#include <stdint.h>

#include "mc_boot.h"

#define MC_BSP_SYSCLK_HZ 25000000u /* AN385 SYSCLK, also SysTick's processor clock */

#define MC_BSP_BOOT_BYTES 0x8000u
#define MC_BSP_APP_BASE 0x00008000u
#define MC_BSP_DATA_BASE 0x20000000u
#define MC_BSP_DATA_BYTES 0x00400000u
#define MC_BSP_NOINIT_BYTES 0x1000u
#define MC_BSP_FLASH_BASE 0x21000000u
#define MC_BSP_FLASH_BYTES 0x01000000u

/** The image target of this board (hil/image.py TARGETS["qemu-m3"]; flash_begin's target). */
#define MC_BSP_TARGET 3u
#define MC_BSP_IMAGE_MAGIC UINT32_C(0x334D434D) /* "MCM3" little-endian */

/* CMSDK APB UART */
#define MC_BSP_UART0 0x40004000u
#define MC_BSP_UART_DATA 0x00u
#define MC_BSP_UART_STATE 0x04u
#define MC_BSP_UART_CTRL 0x08u
#define MC_BSP_UART_INT 0x0Cu /* INTSTATUS (read) / INTCLEAR (write) */
#define MC_BSP_UART_BAUDDIV 0x10u
#define MC_BSP_UART_TXFULL 1u
#define MC_BSP_UART_RXFULL 2u
#define MC_BSP_UART_TX_EN 1u
#define MC_BSP_UART_RX_EN 2u
#define MC_BSP_UART_TX_INT 4u
#define MC_BSP_UART_RX_INT 8u
#define MC_BSP_IRQ_UART0_RX 0u
#define MC_BSP_IRQ_UART0_TX 1u

/* System control space */
#define MC_BSP_SYST_CSR 0xE000E010u
#define MC_BSP_SYST_RVR 0xE000E014u
#define MC_BSP_SYST_CVR 0xE000E018u
#define MC_BSP_NVIC_ISER0 0xE000E100u
#define MC_BSP_SCB_VTOR 0xE000ED08u
#define MC_BSP_SCB_AIRCR 0xE000ED0Cu
#define MC_BSP_AIRCR_SYSRESETREQ UINT32_C(0x05FA0004) /* VECTKEY | SYSRESETREQ */

#define MC_BSP_REG(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

/** The vector table (ARMv7-M): words 7 and 8 (reserved by the architecture) carry the image
 * magic and the board target; IRQs 0 and 1 are UART0 RX / TX. */
typedef void (*mc_bsp_handler_t)(void);
typedef struct {
    const uint32_t *stack_top;
    mc_bsp_handler_t reset, nmi, hard_fault, mem_manage, bus_fault, usage_fault;
    uint32_t magic, target, reserved9, reserved10;
    mc_bsp_handler_t svc, debug_mon;
    uint32_t reserved13;
    mc_bsp_handler_t pend_sv, systick;
    mc_bsp_handler_t irq[32];
} mc_bsp_vectors_t;

/** Written by the boot stage for the application, at the top of the no-init RAM: the bank
 * it booted, or MC_BOOT_NO_BANK when it started the image found at MC_BSP_APP_BASE (the
 * factory image a debugger loaded: QEMU's -device loader, restored at every reset). */
typedef struct {
    uint32_t magic;
    uint32_t bank;
} mc_bsp_boot_info_t;
#define MC_BSP_BOOT_INFO ((volatile mc_bsp_boot_info_t *)(uintptr_t)(MC_BSP_DATA_BASE + MC_BSP_DATA_BYTES - 16u))
#define MC_BSP_BOOT_INFO_MAGIC UINT32_C(0x544F4F42) /* "BOOT" */

/** The board's main (mc_bsp_boot.c or mc_bsp_app.c), called by the reset handler. */
void mc_bsp_main(void);
/** Interrupt handlers the board's main module provides (mc_bsp_startup.c has weak defaults). */
void mc_bsp_systick_handler(void);
void mc_bsp_uart0_rx_handler(void);
void mc_bsp_uart0_tx_handler(void);

/** The flash seam of mc_boot.h over the PSRAM region (NOR semantics: erase to 0xFF, program
 * clears bits only). */
void mc_bsp_flash_ops(mc_boot_flash_t *ops);
/** 1 when image (n bytes, its vector table first, linked at MC_BSP_APP_BASE) may be started
 * on this board: magic and target, a stack in the data RAM, a reset vector inside it. */
int32_t mc_bsp_image_ok(const void *image, uint32_t n);

#endif /* MC_BSP_H */
