/*
 * mc_bsp_boot.c -- the boot stage (at address 0, restored by QEMU at every reset like a
 * boot ROM): mc_boot_init() selects the newest bank whose commit record and image CRC-32
 * check (the application's bootloader, the same code), the image is copied to
 * MC_BSP_APP_BASE and started.  A bank whose image fails mc_bsp_image_ok() is passed over
 * for the other; with no bank to run, the factory image already at MC_BSP_APP_BASE is
 * started when it checks, else the CPU waits.
 */
#include <string.h>

#include "mc_bsp.h"

static mc_boot_flash_t mc_bsp_boot_flash;
static mc_boot_t mc_bsp_boot;

static void mc_bsp_start(uint32_t bank)
{
    const mc_bsp_vectors_t *v = (const mc_bsp_vectors_t *)(uintptr_t)MC_BSP_APP_BASE;
    MC_BSP_BOOT_INFO->magic = MC_BSP_BOOT_INFO_MAGIC;
    MC_BSP_BOOT_INFO->bank = bank;
    MC_BSP_REG(MC_BSP_SCB_VTOR) = MC_BSP_APP_BASE;
    __asm__ volatile("msr msp, %0\n\tbx %1" : : "r"(v->stack_top), "r"(v->reset) : "memory");
}

void mc_bsp_main(void)
{
    uint32_t k, order[2];
    mc_bsp_flash_ops(&mc_bsp_boot_flash);
    mc_boot_init(&mc_bsp_boot, &mc_bsp_boot_flash, MC_BSP_TARGET);
    order[0] = mc_bsp_boot.run_bank;
    order[1] = mc_bsp_boot.run_bank == MC_BOOT_NO_BANK ? MC_BOOT_NO_BANK : mc_bsp_boot.run_bank ^ 1u;
    for (k = 0; k < 2u; k++) {
        uint32_t bank = order[k];
        const mc_boot_image_t *img;
        const void *src;
        if (bank == MC_BOOT_NO_BANK || !mc_bsp_boot.bank[bank].valid) {
            continue;
        }
        img = &mc_bsp_boot.bank[bank];
        src = (const void *)(uintptr_t)(MC_BSP_FLASH_BASE + bank * MC_BOOT_BANK_STRIDE + MC_BOOT_SECTOR);
        if (mc_bsp_image_ok(src, img->length)) {
            memcpy((void *)(uintptr_t)MC_BSP_APP_BASE, src, img->length);
            mc_bsp_start(bank);
        }
    }
    if (mc_bsp_image_ok((const void *)(uintptr_t)MC_BSP_APP_BASE, MC_BOOT_BANK_BYTES)) {
        mc_bsp_start(MC_BOOT_NO_BANK);
    }
}
