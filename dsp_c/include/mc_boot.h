/*
 * mc_boot.h -- the block bootloader of the bench board: two banks (A = 0, B = 1) of one target
 * region, each a commit-record sector followed by the image area, behind a flash seam of
 * three operations (read, sector erase, program).  Protocol: flash_begin / flash_write /
 * flash_bitmap / flash_verify / flash_commit / flash_status of hil/protocol.toml; the image
 * format is hil/image.py (the board gets the header's fields in flash_begin, the payload in
 * blocks).
 *
 * Staging always goes to the bank that is not running.  flash_begin erases the staging bank's
 * commit record first (the running bank is never touched), then its image area.  Blocks may
 * arrive in any order and more than once (a bitmap in RAM; a block already written with the
 * same data is accepted, with other data refused: conflict); each is programmed, read back and
 * checked against the block's CRC-16.  flash_verify computes the CRC-32 over the staged bytes;
 * flash_commit writes the commit record (magic, seq, header fields, its own CRC-32) last: it
 * is the only commit point.  At boot, a bank is valid when its record is intact *and* the
 * CRC-32 of its image area equals the record's; the valid bank with the highest seq runs.  A
 * power cut at any moment before the record's last byte therefore boots the old image.
 *
 * A flash_begin with the same header as the open session resumes it (keeps the bitmap), so a
 * host that lost its link, or a new host process, sends only the missing blocks.  The session
 * lives in RAM: after a reset the host starts again (the old image runs meanwhile).
 *
 * Portability as mc_proto.h: C99, no malloc, no globals, bytes in mc_proto_byte_t.
 */
#ifndef MC_BOOT_H
#define MC_BOOT_H

#include <stdint.h>

#include "mc_proto.h"

#ifdef __cplusplus
extern "C" {
#endif

#define MC_BOOT_SECTOR 4096u                    /**< erase unit, bytes */
#define MC_BOOT_BANK_BYTES (96u * MC_BOOT_SECTOR) /**< image capacity of a bank: 384 KiB */
#define MC_BOOT_BANK_STRIDE (MC_BOOT_SECTOR + MC_BOOT_BANK_BYTES)
#define MC_BOOT_FLASH_BYTES (2u * MC_BOOT_BANK_STRIDE) /**< the region: record + image, twice */
#define MC_BOOT_BLOCK 128u                      /**< flash_write block, bytes */
#define MC_BOOT_MAX_BLOCKS (MC_BOOT_BANK_BYTES / MC_BOOT_BLOCK)
#define MC_BOOT_RECORD_BYTES 32u
#define MC_BOOT_RECORD_MAGIC UINT32_C(0x4B434D48) /* "HMCK" little-endian */
#define MC_BOOT_NO_BANK 0xFFu
#define MC_BOOT_TARGET_DSP 1u
#define MC_BOOT_TARGET_FPGA 2u

/** Session states (flash_status.state). */
#define MC_BOOT_IDLE 0u
#define MC_BOOT_STAGING 1u
#define MC_BOOT_VERIFIED 2u
#define MC_BOOT_COMMITTED 3u

/** The flash seam (a board HAL provides it; the emulator's is a byte array, mc_fw_hal_emu.c).
 * Addresses are bytes from the start of the region; each returns 0 on success. */
typedef struct {
    void *ctx;
    int32_t (*read)(void *ctx, uint32_t addr, mc_proto_byte_t *d, uint32_t n);
    int32_t (*erase)(void *ctx, uint32_t addr); /**< the MC_BOOT_SECTOR sector at addr -> 0xFF */
    int32_t (*program)(void *ctx, uint32_t addr, const mc_proto_byte_t *d, uint32_t n); /**< NOR: bits 1 -> 0 */
} mc_boot_flash_t;

typedef struct {
    uint32_t valid, seq, target, version, length, crc32;
} mc_boot_image_t;

typedef struct {
    const mc_boot_flash_t *flash;
    uint32_t target;
    uint32_t run_bank;            /**< selected at boot, MC_BOOT_NO_BANK: none */
    mc_boot_image_t bank[2];      /**< the commit record of each bank (valid: record and image intact) */
    uint32_t next_bank;           /**< what the next boot runs */
    /* session */
    uint32_t state, stage, version, length, crc32, n_blocks, n_done, errors;
    uint32_t bits[(MC_BOOT_MAX_BLOCKS + 31u) / 32u];
} mc_boot_t;

/** Boot: read both records, check them and their images, select the newest valid bank. */
void mc_boot_init(mc_boot_t *b, const mc_boot_flash_t *flash, uint32_t target);
/** The running image (valid == 0: none). */
const mc_boot_image_t *mc_boot_running(const mc_boot_t *b);
/** 1 when cmd is a flash command (MC_PROTO_CMD_FLASH_*). */
int32_t mc_boot_is_command(uint32_t cmd);
/** Execute flash command cmd with request q[0..qn); the response payload goes to p (room
 * bytes); returns its length, or 0 with *err set. */
uint32_t mc_boot_command(mc_boot_t *b, uint32_t cmd, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p,
                         uint32_t room, uint32_t *err);

#ifdef __cplusplus
}
#endif

#endif /* MC_BOOT_H */
