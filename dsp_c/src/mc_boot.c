/*
 * mc_boot.c -- the block bootloader (see mc_boot.h).  Request/response layouts and error
 * codes come from the generated mc_proto_defs.h (hil/protocol.toml).
 */
#include "mc_boot.h"

#define MC_BOOT_CHUNK 64u

static uint32_t mc_boot_record_addr(uint32_t bank)
{
    return bank * MC_BOOT_BANK_STRIDE;
}

static uint32_t mc_boot_data_addr(uint32_t bank)
{
    return bank * MC_BOOT_BANK_STRIDE + MC_BOOT_SECTOR;
}

/** CRC-32 of n bytes of flash from addr; 0 on success. */
static int32_t mc_boot_crc32(const mc_boot_t *b, uint32_t addr, uint32_t n, uint32_t *out)
{
    mc_proto_byte_t buf[MC_BOOT_CHUNK];
    uint32_t crc = UINT32_C(0xFFFFFFFF), done = 0;
    while (done < n) {
        uint32_t m = n - done < MC_BOOT_CHUNK ? n - done : MC_BOOT_CHUNK;
        if (b->flash->read(b->flash->ctx, addr + done, buf, m) != 0) {
            return -1;
        }
        crc = mc_proto_crc32_update(crc, buf, m);
        done += m;
    }
    *out = ~crc;
    return 0;
}

static void mc_boot_read_record(const mc_boot_t *b, uint32_t bank, mc_boot_image_t *img)
{
    mc_proto_byte_t r[MC_BOOT_RECORD_BYTES];
    uint32_t crc;
    img->valid = 0;
    img->seq = img->target = img->version = img->length = img->crc32 = 0;
    if (b->flash->read(b->flash->ctx, mc_boot_record_addr(bank), r, MC_BOOT_RECORD_BYTES) != 0) {
        return;
    }
    if (mc_proto_get_u32(r) != MC_BOOT_RECORD_MAGIC ||
        ~mc_proto_crc32_update(UINT32_C(0xFFFFFFFF), r, 28u) != mc_proto_get_u32(r + 28u)) {
        return; /* erased, torn or foreign: not committed */
    }
    img->seq = mc_proto_get_u32(r + 4u);
    img->target = mc_proto_get_u32(r + 8u);
    img->version = mc_proto_get_u32(r + 12u);
    img->length = mc_proto_get_u32(r + 16u);
    img->crc32 = mc_proto_get_u32(r + 20u);
    if (img->target != b->target || img->length == 0u || img->length > MC_BOOT_BANK_BYTES ||
        mc_boot_crc32(b, mc_boot_data_addr(bank), img->length, &crc) != 0 || crc != img->crc32) {
        return; /* a record whose image does not check: never boot it */
    }
    img->valid = 1;
}

static uint32_t mc_boot_newest(const mc_boot_t *b)
{
    if (b->bank[0].valid && b->bank[1].valid) {
        /* seq compared modulo 2**32 (a wrapped counter still orders) */
        return (uint32_t)(b->bank[1].seq - b->bank[0].seq) < UINT32_C(0x80000000) ? 1u : 0u;
    }
    if (b->bank[0].valid) {
        return 0u;
    }
    return b->bank[1].valid ? 1u : MC_BOOT_NO_BANK;
}

void mc_boot_init(mc_boot_t *b, const mc_boot_flash_t *flash, uint32_t target)
{
    uint32_t k;
    b->flash = flash;
    b->target = target;
    mc_boot_read_record(b, 0u, &b->bank[0]);
    mc_boot_read_record(b, 1u, &b->bank[1]);
    b->run_bank = mc_boot_newest(b);
    b->next_bank = b->run_bank;
    b->state = MC_BOOT_IDLE;
    b->stage = b->run_bank == 0u ? 1u : 0u;
    b->version = b->length = b->crc32 = b->n_blocks = b->n_done = b->errors = 0;
    for (k = 0; k < (MC_BOOT_MAX_BLOCKS + 31u) / 32u; k++) {
        b->bits[k] = 0;
    }
}

const mc_boot_image_t *mc_boot_running(const mc_boot_t *b)
{
    static const mc_boot_image_t none = {0, 0, 0, 0, 0, 0};
    return b->run_bank == MC_BOOT_NO_BANK ? &none : &b->bank[b->run_bank];
}

int32_t mc_boot_is_command(uint32_t cmd)
{
    return cmd == MC_PROTO_CMD_FLASH_BEGIN || cmd == MC_PROTO_CMD_FLASH_WRITE || cmd == MC_PROTO_CMD_FLASH_BITMAP ||
           cmd == MC_PROTO_CMD_FLASH_VERIFY || cmd == MC_PROTO_CMD_FLASH_COMMIT || cmd == MC_PROTO_CMD_FLASH_STATUS;
}

/* The commands validate every field and precondition before they touch flash or session: a
 * refused request (any error status) leaves flash, bitmap, session and banks as they were.
 * errors counts events (like the firmware's log): it moves on a flash fault or a bad block
 * CRC-16.  Only a fault of the flash itself (flash_failed, a read-back that differs) can leave
 * the staging bank partly erased or programmed -- never the running bank, never a record that
 * boots. */
static uint32_t mc_boot_fail(mc_boot_t *b, uint32_t *err, uint32_t code)
{
    if (code == MC_PROTO_ERR_FLASH_FAILED || code == MC_PROTO_ERR_BLOCK_CRC) {
        b->errors++;
    }
    *err = code;
    return 0;
}

static uint32_t mc_boot_begin(mc_boot_t *b, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p, uint32_t *err)
{
    uint32_t target, version, length, crc32, resumed = 0, k;
    if (qn != MC_PROTO_FLASH_BEGIN_REQ_SIZE) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_BAD_LENGTH);
    }
    target = mc_proto_get_u8(q + MC_PROTO_FLASH_BEGIN_REQ_TARGET);
    version = mc_proto_get_u32(q + MC_PROTO_FLASH_BEGIN_REQ_VERSION);
    length = mc_proto_get_u32(q + MC_PROTO_FLASH_BEGIN_REQ_LENGTH);
    crc32 = mc_proto_get_u32(q + MC_PROTO_FLASH_BEGIN_REQ_CRC32);
    if (target != b->target) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_WRONG_TARGET);
    }
    if (length == 0u || length > MC_BOOT_BANK_BYTES) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_BAD_ARGUMENT);
    }
    if (b->state != MC_BOOT_IDLE && version == b->version &&
        length == b->length && crc32 == b->crc32) {
        resumed = 1; /* the same image: keep what is written (and a commit: idempotent) */
    } else {
        uint32_t stage = b->run_bank == 0u ? 1u : 0u, a;
        b->state = MC_BOOT_IDLE;
        /* the record first: from here on the staging bank is not bootable */
        if (b->flash->erase(b->flash->ctx, mc_boot_record_addr(stage)) != 0) {
            return mc_boot_fail(b, err, MC_PROTO_ERR_FLASH_FAILED);
        }
        b->bank[stage].valid = 0;
        if (b->next_bank == stage) {
            b->next_bank = b->run_bank;
        }
        for (a = 0; a < length; a += MC_BOOT_SECTOR) {
            if (b->flash->erase(b->flash->ctx, mc_boot_data_addr(stage) + a) != 0) {
                return mc_boot_fail(b, err, MC_PROTO_ERR_FLASH_FAILED);
            }
        }
        b->stage = stage;
        b->version = version;
        b->length = length;
        b->crc32 = crc32;
        b->n_blocks = (length + MC_BOOT_BLOCK - 1u) / MC_BOOT_BLOCK;
        b->n_done = 0;
        for (k = 0; k < (MC_BOOT_MAX_BLOCKS + 31u) / 32u; k++) {
            b->bits[k] = 0;
        }
        b->state = MC_BOOT_STAGING;
    }
    mc_proto_put_u8(p + MC_PROTO_FLASH_BEGIN_RSP_BANK, b->stage);
    mc_proto_put_u8(p + MC_PROTO_FLASH_BEGIN_RSP_RESUMED, resumed);
    mc_proto_put_u16(p + MC_PROTO_FLASH_BEGIN_RSP_BLOCK_SIZE, MC_BOOT_BLOCK);
    mc_proto_put_u32(p + MC_PROTO_FLASH_BEGIN_RSP_N_BLOCKS, b->n_blocks);
    mc_proto_put_u32(p + MC_PROTO_FLASH_BEGIN_RSP_N_DONE, b->n_done);
    return MC_PROTO_FLASH_BEGIN_RSP_SIZE;
}

static uint32_t mc_boot_write(mc_boot_t *b, const mc_proto_byte_t *q, uint32_t qn, uint32_t *err)
{
    mc_proto_byte_t back[MC_BOOT_BLOCK];
    uint32_t off, crc, n, blk, addr, k;
    const mc_proto_byte_t *d = q + MC_PROTO_FLASH_WRITE_REQ_DATA;
    if (qn < MC_PROTO_FLASH_WRITE_REQ_SIZE) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_BAD_LENGTH);
    }
    if (b->state == MC_BOOT_IDLE) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_NOT_READY);
    }
    off = mc_proto_get_u32(q + MC_PROTO_FLASH_WRITE_REQ_OFFSET);
    crc = mc_proto_get_u16(q + MC_PROTO_FLASH_WRITE_REQ_BLOCK_CRC16);
    n = qn - MC_PROTO_FLASH_WRITE_REQ_SIZE;
    if (off % MC_BOOT_BLOCK != 0u || off >= b->length) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_BAD_ARGUMENT);
    }
    if (n != (b->length - off < MC_BOOT_BLOCK ? b->length - off : MC_BOOT_BLOCK)) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_BAD_LENGTH);
    }
    if (mc_proto_crc16(d, n, 0xFFFFu) != crc) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_BLOCK_CRC);
    }
    blk = off / MC_BOOT_BLOCK;
    addr = mc_boot_data_addr(b->stage) + off;
    if ((b->bits[blk / 32u] >> (blk % 32u)) & 1u) { /* a re-write: idempotent when the same */
        if (b->flash->read(b->flash->ctx, addr, back, n) != 0) {
            return mc_boot_fail(b, err, MC_PROTO_ERR_FLASH_FAILED);
        }
        for (k = 0; k < n; k++) {
            if ((back[k] & 0xFFu) != (d[k] & 0xFFu)) {
                return mc_boot_fail(b, err, MC_PROTO_ERR_CONFLICT);
            }
        }
        return 0;
    }
    if (b->flash->program(b->flash->ctx, addr, d, n) != 0 || b->flash->read(b->flash->ctx, addr, back, n) != 0) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_FLASH_FAILED);
    }
    if (mc_proto_crc16(back, n, 0xFFFFu) != crc) {
        /* the read-back differs: not marked written, the host sends the block again (a
         * second program pulse clears bits the first left set) */
        return mc_boot_fail(b, err, MC_PROTO_ERR_BLOCK_CRC);
    }
    b->bits[blk / 32u] |= UINT32_C(1) << (blk % 32u);
    b->n_done++;
    b->state = MC_BOOT_STAGING; /* a new block invalidates an earlier verify */
    return 0;
}

static uint32_t mc_boot_bitmap(mc_boot_t *b, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p,
                               uint32_t room, uint32_t *err)
{
    uint32_t first, j, nbytes;
    if (qn != MC_PROTO_FLASH_BITMAP_REQ_SIZE) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_BAD_LENGTH);
    }
    first = mc_proto_get_u32(q + MC_PROTO_FLASH_BITMAP_REQ_FIRST);
    if (first % 8u != 0u || first > b->n_blocks) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_BAD_ARGUMENT);
    }
    nbytes = (b->n_blocks - first + 7u) / 8u;
    if (nbytes > room - MC_PROTO_FLASH_BITMAP_RSP_SIZE) {
        nbytes = room - MC_PROTO_FLASH_BITMAP_RSP_SIZE;
    }
    for (j = 0; j < nbytes; j++) {
        uint32_t blk = first + 8u * j; /* a multiple of 8: one byte of one word */
        mc_proto_put_u8(p + MC_PROTO_FLASH_BITMAP_RSP_BITS + j, b->bits[blk / 32u] >> (blk % 32u));
    }
    mc_proto_put_u32(p + MC_PROTO_FLASH_BITMAP_RSP_FIRST, first);
    mc_proto_put_u32(p + MC_PROTO_FLASH_BITMAP_RSP_N_BLOCKS, b->n_blocks);
    return MC_PROTO_FLASH_BITMAP_RSP_SIZE + nbytes;
}

static uint32_t mc_boot_verify(mc_boot_t *b, uint32_t qn, mc_proto_byte_t *p, uint32_t *err)
{
    uint32_t crc;
    if (qn != MC_PROTO_FLASH_VERIFY_REQ_SIZE) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_BAD_LENGTH);
    }
    if (b->state == MC_BOOT_IDLE) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_NOT_READY);
    }
    if (b->n_done != b->n_blocks) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_NOT_READY);
    }
    if (mc_boot_crc32(b, mc_boot_data_addr(b->stage), b->length, &crc) != 0) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_FLASH_FAILED);
    }
    if (crc != b->crc32) {
        /* a refusal changes nothing: a session verified before keeps its state, and commit
         * checks the bytes again before it writes the record */
        return mc_boot_fail(b, err, MC_PROTO_ERR_VERIFY_FAILED);
    }
    if (b->state != MC_BOOT_COMMITTED) {
        b->state = MC_BOOT_VERIFIED;
    }
    mc_proto_put_u32(p + MC_PROTO_FLASH_VERIFY_RSP_CRC32, crc);
    mc_proto_put_u32(p + MC_PROTO_FLASH_VERIFY_RSP_LENGTH, b->length);
    return MC_PROTO_FLASH_VERIFY_RSP_SIZE;
}

static uint32_t mc_boot_commit(mc_boot_t *b, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p, uint32_t *err)
{
    mc_proto_byte_t r[MC_BOOT_RECORD_BYTES];
    uint32_t seq, crc, other = b->stage ^ 1u;
    if (qn != MC_PROTO_FLASH_COMMIT_REQ_SIZE) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_BAD_LENGTH);
    }
    if (b->state != MC_BOOT_VERIFIED && b->state != MC_BOOT_COMMITTED) { /* never commit what was not verified */
        return mc_boot_fail(b, err, MC_PROTO_ERR_NOT_READY);
    }
    if (mc_proto_get_u32(q + MC_PROTO_FLASH_COMMIT_REQ_CRC32) != b->crc32) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_VERIFY_FAILED);
    }
    if (b->state == MC_BOOT_COMMITTED) { /* a repeated commit: the record is written */
        seq = b->bank[b->stage].seq;
        goto answer;
    }
    /* the staged bytes once more, now: a bank that changed since flash_verify is refused
     * before the record (which can not be taken back) is programmed */
    if (mc_boot_crc32(b, mc_boot_data_addr(b->stage), b->length, &crc) != 0) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_FLASH_FAILED);
    }
    if (crc != b->crc32) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_VERIFY_FAILED);
    }
    seq = b->bank[other].valid ? b->bank[other].seq + 1u : 1u;
    mc_proto_put_u32(r, MC_BOOT_RECORD_MAGIC);
    mc_proto_put_u32(r + 4u, seq);
    mc_proto_put_u32(r + 8u, b->target);
    mc_proto_put_u32(r + 12u, b->version);
    mc_proto_put_u32(r + 16u, b->length);
    mc_proto_put_u32(r + 20u, b->crc32);
    mc_proto_put_u32(r + 24u, UINT32_C(0xFFFFFFFF));
    mc_proto_put_u32(r + 28u, ~mc_proto_crc32_update(UINT32_C(0xFFFFFFFF), r, 28u));
    if (b->flash->program(b->flash->ctx, mc_boot_record_addr(b->stage), r, MC_BOOT_RECORD_BYTES) != 0) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_FLASH_FAILED);
    }
    mc_boot_read_record(b, b->stage, &b->bank[b->stage]); /* read back: the bank must now boot */
    if (!b->bank[b->stage].valid || b->bank[b->stage].seq != seq) {
        return mc_boot_fail(b, err, MC_PROTO_ERR_FLASH_FAILED);
    }
    b->next_bank = b->stage;
    b->state = MC_BOOT_COMMITTED;
answer:
    mc_proto_put_u8(p + MC_PROTO_FLASH_COMMIT_RSP_BANK, b->stage);
    mc_proto_put_u8(p + MC_PROTO_FLASH_COMMIT_RSP_BANK + 1u, 0);
    mc_proto_put_u16(p + MC_PROTO_FLASH_COMMIT_RSP_BANK + 2u, 0);
    mc_proto_put_u32(p + MC_PROTO_FLASH_COMMIT_RSP_SEQ, seq);
    return MC_PROTO_FLASH_COMMIT_RSP_SIZE;
}

static uint32_t mc_boot_status(const mc_boot_t *b, mc_proto_byte_t *p)
{
    mc_proto_put_u8(p + MC_PROTO_FLASH_STATUS_RSP_STATE, b->state);
    mc_proto_put_u8(p + MC_PROTO_FLASH_STATUS_RSP_BANK, b->stage);
    mc_proto_put_u8(p + MC_PROTO_FLASH_STATUS_RSP_RUNNING_BANK, b->run_bank);
    mc_proto_put_u8(p + MC_PROTO_FLASH_STATUS_RSP_NEXT_BANK, b->next_bank);
    mc_proto_put_u8(p + MC_PROTO_FLASH_STATUS_RSP_TARGET, b->target);
    mc_proto_put_u8(p + MC_PROTO_FLASH_STATUS_RSP_TARGET + 1u, 0);
    mc_proto_put_u16(p + MC_PROTO_FLASH_STATUS_RSP_BLOCK_SIZE, MC_BOOT_BLOCK);
    mc_proto_put_u32(p + MC_PROTO_FLASH_STATUS_RSP_VERSION, b->version);
    mc_proto_put_u32(p + MC_PROTO_FLASH_STATUS_RSP_LENGTH, b->length);
    mc_proto_put_u32(p + MC_PROTO_FLASH_STATUS_RSP_CRC32, b->crc32);
    mc_proto_put_u32(p + MC_PROTO_FLASH_STATUS_RSP_N_BLOCKS, b->n_blocks);
    mc_proto_put_u32(p + MC_PROTO_FLASH_STATUS_RSP_N_DONE, b->n_done);
    mc_proto_put_u32(p + MC_PROTO_FLASH_STATUS_RSP_FLASH_ERRORS, b->errors);
    mc_proto_put_u32(p + MC_PROTO_FLASH_STATUS_RSP_BANK_BYTES, MC_BOOT_BANK_BYTES);
    return MC_PROTO_FLASH_STATUS_RSP_SIZE;
}

uint32_t mc_boot_command(mc_boot_t *b, uint32_t cmd, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p,
                         uint32_t room, uint32_t *err)
{
    switch (cmd) {
    case MC_PROTO_CMD_FLASH_BEGIN:
        return mc_boot_begin(b, q, qn, p, err);
    case MC_PROTO_CMD_FLASH_WRITE:
        return mc_boot_write(b, q, qn, err);
    case MC_PROTO_CMD_FLASH_BITMAP:
        return mc_boot_bitmap(b, q, qn, p, room, err);
    case MC_PROTO_CMD_FLASH_VERIFY:
        return mc_boot_verify(b, qn, p, err);
    case MC_PROTO_CMD_FLASH_COMMIT:
        return mc_boot_commit(b, q, qn, p, err);
    case MC_PROTO_CMD_FLASH_STATUS:
        if (qn != MC_PROTO_FLASH_STATUS_REQ_SIZE) {
            *err = MC_PROTO_ERR_BAD_LENGTH;
            return 0;
        }
        return mc_boot_status(b, p);
    default:
        *err = MC_PROTO_ERR_UNKNOWN_COMMAND;
        return 0;
    }
}
