/*
 * mc_bsp_startup.c -- reset handler and vector table of the boot stage and of the
 * application (one file, linked into both: mc_bsp_boot.ld, mc_bsp_app.ld).
 */
#include <stdint.h>
#include <string.h>

#include "mc_bsp.h"

/* from the linker script */
extern const uint32_t __stack_top[];
extern const uint32_t __data_load[];
extern uint32_t __data_start[], __data_end[], __bss_start[], __bss_end[];

void mc_bsp_reset_handler(void);
static void mc_bsp_fault(void);

static void mc_bsp_fault(void)
{
    for (;;) { /* a fault stops the board; the host's next request times out */
        __asm__ volatile("wfi");
    }
}

/* the boot stage takes no interrupts: the application module defines these */
__attribute__((weak)) void mc_bsp_systick_handler(void)
{
}

__attribute__((weak)) void mc_bsp_uart0_rx_handler(void)
{
}

__attribute__((weak)) void mc_bsp_uart0_tx_handler(void)
{
}

__attribute__((section(".vectors"), used)) const mc_bsp_vectors_t mc_bsp_vectors = {
    __stack_top,
    mc_bsp_reset_handler,
    mc_bsp_fault,
    mc_bsp_fault,
    mc_bsp_fault,
    mc_bsp_fault,
    mc_bsp_fault,
    MC_BSP_IMAGE_MAGIC,
    MC_BSP_TARGET,
    0u,
    0u,
    mc_bsp_fault,
    mc_bsp_fault,
    0u,
    mc_bsp_fault,
    mc_bsp_systick_handler,
    {mc_bsp_uart0_rx_handler, mc_bsp_uart0_tx_handler},
};

void mc_bsp_reset_handler(void)
{
    size_t n_data = (size_t)((uintptr_t)__data_end - (uintptr_t)__data_start);
    size_t n_bss = (size_t)((uintptr_t)__bss_end - (uintptr_t)__bss_start);
    memcpy(__data_start, __data_load, n_data);
    memset(__bss_start, 0, n_bss);
    mc_bsp_main();
    mc_bsp_fault();
}

int32_t mc_bsp_image_ok(const void *image, uint32_t n)
{
    const mc_bsp_vectors_t *v = (const mc_bsp_vectors_t *)image;
    uint32_t sp = (uint32_t)(uintptr_t)v->stack_top, pc = (uint32_t)(uintptr_t)v->reset;
    if (n < (uint32_t)sizeof(mc_bsp_vectors_t) || v->magic != MC_BSP_IMAGE_MAGIC || v->target != MC_BSP_TARGET) {
        return 0;
    }
    if (sp <= MC_BSP_DATA_BASE || sp > MC_BSP_DATA_BASE + MC_BSP_DATA_BYTES - MC_BSP_NOINIT_BYTES) {
        return 0;
    }
    /* a Thumb address inside the image as it runs (from MC_BSP_APP_BASE) */
    return (pc & 1u) != 0u && pc - 1u >= MC_BSP_APP_BASE && pc - 1u < MC_BSP_APP_BASE + n ? 1 : 0;
}
