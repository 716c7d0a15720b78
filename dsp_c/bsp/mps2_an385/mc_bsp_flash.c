/*
 * mc_bsp_flash.c -- the flash seam of mc_boot.h over the PSRAM at MC_BSP_FLASH_BASE (a
 * shared memory-backend file under QEMU): NOR semantics as the host board's
 * (dsp_c/host/mc_fw_hal_emu.c), erase sets a sector to 0xFF, program clears bits only.
 */
#include "mc_bsp.h"

static volatile uint8_t *mc_bsp_flash_at(uint32_t addr)
{
    return (volatile uint8_t *)(uintptr_t)(MC_BSP_FLASH_BASE + addr);
}

static int32_t mc_bsp_flash_read(void *ctx, uint32_t addr, mc_proto_byte_t *d, uint32_t n)
{
    uint32_t i;
    (void)ctx;
    if (addr > MC_BOOT_FLASH_BYTES || n > MC_BOOT_FLASH_BYTES - addr) {
        return -1;
    }
    for (i = 0; i < n; i++) {
        d[i] = mc_bsp_flash_at(addr)[i];
    }
    return 0;
}

static int32_t mc_bsp_flash_erase(void *ctx, uint32_t addr)
{
    uint32_t i, a0 = addr - addr % MC_BOOT_SECTOR;
    (void)ctx;
    if (a0 + MC_BOOT_SECTOR > MC_BOOT_FLASH_BYTES) {
        return -1;
    }
    for (i = 0; i < MC_BOOT_SECTOR; i++) {
        mc_bsp_flash_at(a0)[i] = 0xFFu;
    }
    return 0;
}

static int32_t mc_bsp_flash_program(void *ctx, uint32_t addr, const mc_proto_byte_t *d, uint32_t n)
{
    uint32_t i;
    (void)ctx;
    if (addr > MC_BOOT_FLASH_BYTES || n > MC_BOOT_FLASH_BYTES - addr) {
        return -1;
    }
    for (i = 0; i < n; i++) {
        volatile uint8_t *p = mc_bsp_flash_at(addr) + i;
        *p = (uint8_t)(*p & d[i] & 0xFFu);
    }
    return 0;
}

void mc_bsp_flash_ops(mc_boot_flash_t *ops)
{
    ops->ctx = 0;
    ops->read = mc_bsp_flash_read;
    ops->erase = mc_bsp_flash_erase;
    ops->program = mc_bsp_flash_program;
}
