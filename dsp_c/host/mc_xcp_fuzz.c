/*
 * mc_xcp_fuzz.c -- random and mutated XCP command packets into mc_xcp_command (host-only; built
 * with UBSan + ASan by tests/test_calibration.py): nothing may crash or read outside the window
 * and the identification (ID_SIZE bytes at ID_ADDR, just past the window), every answer fits a
 * CTO, every positive UPLOAD / SHORT_UPLOAD answer holds the window's or the identification's
 * bytes, every positive GET_ID names its identification string (ID_EPK_* for ASCII and EPK,
 * ID_NAME_* for the A2L's name: its MTA and length; no other type answered) and every positive
 * GET_DAQ_EVENT_INFO the event's name (ID_EVENT_*, the region's last string, unterminated);
 * DOWNLOAD into the calibration range [WR_OFF, WR_OFF + WR_SIZE): the write callback is called
 * only with whole aligned words inside the range (it applies them to the window, refusing a
 * write whose first byte is 0xEE); a positive DOWNLOAD moves the MTA past its bytes, a refused
 * one leaves it; master block mode (DOWNLOAD of a whole block + DOWNLOAD_NEXTs, counts mutated)
 * the same (an ERR_SEQUENCE names the count the block expected and drops it).  Every packet
 * goes through mc_xcp_command_ctr with its frame's CTR, one in 16 twice: the copy is answered as
 * the first was and changes no byte of the slave's state.  DAQ: the configuration commands
 * (valid sequences, cut short, mutated, entries around the window) and an event every few
 * packets: every DTO fits MAX_DTO, its PID names an ODT of a running list (the MSB only right
 * after a lost DTO), its counter is the event's, its timestamp the one given, its bytes the
 * window's or the identification's at the entries;
 * the transmitter refuses every 7th DTO (a full queue): each refusal is counted as an overload.
 * XCP on SxI: every packet also goes through mc_xcp_sxi_frame and the receiver, one frame in 8
 * with a byte changed: an intact frame comes out as sent, a changed one (LEN kept) never.
 * PGM on a bootloader (mc_boot.c) over a RAM flash: 1 packet in 64 a PGM command (cut short or
 * mutated), and
 * 1 packet in 4096 starts a PGM script -- PROGRAM_START, SET_MTA, PROGRAM_CLEAR, the image
 * (a good hil/image.py header and a payload) by PROGRAM (standard or master block mode),
 * PROGRAM_VERIFY, PROGRAM_RESET -- its packets mutated now and then; the busy test refuses 1 in 8.
 * The flash seam refuses (and counts as a failure) any erase or program outside the bank that does
 * not run; a PROGRAM_START while busy must be ERR_GENERIC; after an answered PROGRAM_RESET the
 * board "restarts" (mc_boot_init): a script that ran unmutated must then run the image.
 *
 *     mc_xcp_fuzz N SEED     prints "packets N answered A positive P errors E uploads U writes W
 *                            ids I id_uploads J daq_ok D dtos T overloads O sxi_frames F
 *                            sxi_caught C copies K pgm_ok G flashed L names M"
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mc_xcp.h"

#define MC_XCP_ERR_GENERIC_FUZZ 0x31u

#define WINDOW 300u
#define BASE 0x9000u
#define WR_OFF 40u
#define WR_SIZE 64u
#define ID_ADDR (BASE + WINDOW + 24u)
#define ID_SIZE 33u
/* its strings (mc_xcp.h): the EPK [0, 14), NUL, the A2L's name [15, 25), NUL, event 0's name
 * [26, 33) without a NUL (the region's end ends it) */
#define ID_EPK_OFF 0u
#define ID_EPK_LEN 14u
#define ID_NAME_OFF 15u
#define ID_NAME_LEN 10u
#define ID_EVENT_OFF 26u
#define ID_EVENT_LEN 7u

static uint32_t rng_state;

/* the DAQ side: the slave, the window and identification it samples, the event's state */
static const mc_xcp_t *fx;
static const unsigned char *fmem;
static const char *fid;
static uint32_t fts, fctr, fexpect_msb, fbad;
static unsigned long dtos, refused;

/* every DTO checked against the configuration it was sampled from */
static uint32_t fuzz_dto(void *ctx, const mc_proto_byte_t *d, uint32_t n)
{
    uint32_t pid, l, j, e, k, p;
    (void)ctx;
    if (n == 0u || n > MC_XCP_MAX_DTO) {
        fbad |= 1u;
        return 1u;
    }
    pid = d[0] & 0x7Fu;
    if (((d[0] & MC_XCP_PID_OVERLOAD) != 0u) != (fexpect_msb != 0u)) {
        fbad |= 2u;
    }
    for (l = 0; l < fx->n_lists; l++) {
        const mc_xcp_daq_list_t *dl = &fx->list[l];
        if (pid >= dl->first_odt && pid < dl->first_odt + dl->n_odts && dl->running) {
            break;
        }
    }
    if (l == fx->n_lists) {
        fbad |= 4u;
        return 1u;
    }
    j = pid - fx->list[l].first_odt;
    p = 1u;
    if (j == 0u && (fx->list[l].mode & MC_XCP_DAQ_MODE_DTO_CTR) != 0u) {
        fbad |= d[p++] != (mc_proto_byte_t)(fctr & 0xFFu) ? 8u : 0u;
    }
    if (j == 0u && (fx->list[l].mode & MC_XCP_DAQ_MODE_TIMESTAMP) != 0u) {
        fbad |= mc_proto_get_u32(d + p) != fts ? 16u : 0u;
        p += 4u;
    }
    for (e = 0; e < fx->odt[pid].n_entries; e++) {
        const mc_xcp_odt_entry_t *en = &fx->entry[fx->odt[pid].first_entry + e];
        for (k = 0; k < en->size; k++) {
            unsigned char want = en->id ? (unsigned char)fid[en->off + k] : fmem[en->off + k];
            fbad |= (p >= n || d[p] != want) ? 32u : 0u;
            p++;
        }
    }
    fbad |= p != n ? 64u : 0u;
    if (++dtos % 7u == 0u) {
        refused++;
        fexpect_msb = 1u;
        return 0; /* the queue is full */
    }
    fexpect_msb = 0;
    return 1u;
}

static uint32_t fuzz_clock(void *ctx)
{
    (void)ctx;
    return fts;
}

static unsigned long writes, bad_calls, ids, id_uploads, names;

static uint32_t fuzz_write(void *ctx, uint32_t off, const unsigned char *bytes, uint32_t n)
{
    unsigned char *mem = (unsigned char *)ctx;
    uint32_t i;
    if (n == 0u || n % MC_XCP_WORD != 0u || off < WR_OFF || (off - WR_OFF) % MC_XCP_WORD != 0u ||
        off - WR_OFF > WR_SIZE || n > WR_SIZE - (off - WR_OFF)) {
        bad_calls++;
        return MC_XCP_ERR_GENERIC_FUZZ;
    }
    if (bytes[0] == 0xEEu) {
        return MC_XCP_ERR_OUT_OF_RANGE;
    }
    for (i = 0; i < n; i++) {
        mem[off + i] = bytes[i];
    }
    writes++;
    return 0;
}

static uint32_t rnd(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

/* --- PGM: the bootloader on a RAM flash, NOR semantics; writes only to the bank that does not run */
static mc_proto_byte_t *pflash;
static mc_boot_t pboot;
static unsigned long pgm_bad;

static uint32_t pgm_outside(uint32_t addr, uint32_t n)
{
    uint32_t stage = pboot.run_bank == 0u ? 1u : 0u, lo = stage * MC_BOOT_BANK_STRIDE;
    return addr < lo || n > MC_BOOT_BANK_STRIDE || addr - lo > MC_BOOT_BANK_STRIDE - n;
}

static int32_t pgm_read(void *ctx, uint32_t addr, mc_proto_byte_t *d, uint32_t n)
{
    (void)ctx;
    if (addr > MC_BOOT_FLASH_BYTES || n > MC_BOOT_FLASH_BYTES - addr) {
        return -1;
    }
    memcpy(d, pflash + addr, n);
    return 0;
}

static int32_t pgm_erase(void *ctx, uint32_t addr)
{
    (void)ctx;
    if (addr % MC_BOOT_SECTOR != 0u || pgm_outside(addr, MC_BOOT_SECTOR)) {
        pgm_bad++;
        return -1;
    }
    memset(pflash + addr, 0xFF, MC_BOOT_SECTOR);
    return 0;
}

static int32_t pgm_program(void *ctx, uint32_t addr, const mc_proto_byte_t *d, uint32_t n)
{
    uint32_t i;
    (void)ctx;
    if (pgm_outside(addr, n)) {
        pgm_bad++;
        return -1;
    }
    for (i = 0; i < n; i++) {
        pflash[addr + i] &= d[i];
    }
    return 0;
}

/* the record of every bootloader command PGM runs: a flash command (else a failure) */
static void pgm_log(void *ctx, uint32_t cmd, uint32_t err, const mc_proto_byte_t *q, const mc_proto_byte_t *p)
{
    (void)ctx;
    (void)err;
    (void)q;
    (void)p;
    pgm_bad += mc_boot_is_command(cmd) ? 0u : 1u;
}

static uint32_t pgm_busy_now;
static uint32_t pgm_busy(void *ctx)
{
    (void)ctx;
    return pgm_busy_now;
}

/* the image file the scripts program: a good header (hil/image.py) and PGM_PAYLOAD bytes */
#define PGM_PAYLOAD 200u
#define PGM_FILE (MC_XCP_PGM_HEADER + PGM_PAYLOAD)
static mc_proto_byte_t pfile[PGM_FILE];

static void pgm_image(void)
{
    uint32_t i;
    memset(pfile, 0, sizeof pfile);
    memcpy(pfile, "HKIM", 4);
    mc_proto_put_u16(pfile + 4, 1u);
    mc_proto_put_u16(pfile + 6, MC_XCP_PGM_HEADER);
    pfile[8] = MC_BOOT_TARGET_DSP;
    mc_proto_put_u32(pfile + 12, 0x010203u);
    mc_proto_put_u32(pfile + 16, PGM_PAYLOAD);
    for (i = 0; i < PGM_PAYLOAD; i++) {
        pfile[MC_XCP_PGM_HEADER + i] = (mc_proto_byte_t)(rnd() & 0xFFu);
    }
    mc_proto_put_u32(pfile + 20, ~mc_proto_crc32_update(UINT32_C(0xFFFFFFFF), pfile + MC_XCP_PGM_HEADER, PGM_PAYLOAD));
    mc_proto_put_u32(pfile + 60, ~mc_proto_crc32_update(UINT32_C(0xFFFFFFFF), pfile, 60u));
}

/* packet j of the PGM script (block: PROGRAM in master block mode) into cto; its length, 0 past
 * the end */
static uint32_t pgm_script(uint32_t j, uint32_t block, mc_proto_byte_t *cto)
{
    uint32_t stage = pboot.run_bank == 0u ? 1u : 0u, per = MC_XCP_MAX_CTO - 2u, off, i, len, cnt;
    uint32_t bs = block ? 252u : per, n_prog = 0, b;
    memset(cto, 0, 8);
    for (b = 0; b < PGM_FILE; b += bs) { /* packets of PROGRAM(_NEXT) */
        n_prog += ((PGM_FILE - b < bs ? PGM_FILE - b : bs) + per - 1u) / per;
    }
    if (j == 0u) {
        cto[0] = MC_XCP_CMD_PROGRAM_START;
        return 1u;
    }
    if (j == 1u || j == 3u) {
        cto[0] = MC_XCP_CMD_SET_MTA;
        mc_proto_put_u32(cto + 4, MC_XCP_PGM_SECTOR_START(stage));
        return 8u;
    }
    if (j == 2u) {
        cto[0] = MC_XCP_CMD_PROGRAM_CLEAR;
        mc_proto_put_u32(cto + 4, PGM_FILE);
        return 8u;
    }
    j -= 4u;
    if (j < n_prog) { /* the j-th PROGRAM packet: its offset in the file and its block */
        for (b = 0, off = 0; b < PGM_FILE; b += bs) {
            uint32_t bl = PGM_FILE - b < bs ? PGM_FILE - b : bs, np = (bl + per - 1u) / per;
            if (j < np) {
                off = b + j * per;
                cnt = bl - j * per;
                cto[0] = j == 0u ? MC_XCP_CMD_PROGRAM : MC_XCP_CMD_PROGRAM_NEXT;
                len = cnt < per ? cnt : per;
                cto[1] = (mc_proto_byte_t)cnt;
                for (i = 0; i < len; i++) {
                    cto[2u + i] = pfile[off + i];
                }
                return 2u + len;
            }
            j -= np;
        }
    }
    j -= n_prog;
    if (j == 0u) {
        cto[0] = MC_XCP_CMD_PROGRAM_VERIFY;
        cto[1] = (mc_proto_byte_t)(block ? 1u : 0u);
        mc_proto_put_u16(cto + 2, 2u);
        mc_proto_put_u32(cto + 4, mc_proto_get_u32(pfile + 20));
        return 8u;
    }
    if (j == 1u) {
        cto[0] = MC_XCP_CMD_PROGRAM_RESET;
        return 1u;
    }
    return 0;
}

int main(int argc, char **argv)
{
    /* exactly WINDOW bytes on the heap: ASan reports any read past them */
    unsigned char *mem = (unsigned char *)malloc(WINDOW);
    char *id = (char *)malloc(ID_SIZE); /* the same for the identification */
    static const mc_proto_byte_t valid[][8] = {
        { MC_XCP_CMD_CONNECT, 0 },
        { MC_XCP_CMD_GET_STATUS },
        { MC_XCP_CMD_SET_MTA, 0, 0, 0, 0x00, 0x90, 0, 0 },
        { MC_XCP_CMD_UPLOAD, 7 },
        { MC_XCP_CMD_SHORT_UPLOAD, 4, 0, 0, 0x28, 0x91, 0, 0 },
        { MC_XCP_CMD_SYNCH },
        { MC_XCP_CMD_GET_COMM_MODE_INFO },
        { MC_XCP_CMD_DISCONNECT },
        { MC_XCP_CMD_SET_MTA, 0, 0, 0, 0x28, 0x90, 0, 0 },
        { MC_XCP_CMD_DOWNLOAD, 6, 1, 2, 3, 4, 5, 6 },
        { MC_XCP_CMD_DOWNLOAD, 2, 7, 8 },
        { MC_XCP_CMD_DOWNLOAD, 6, 0xEE, 2, 3, 4, 5, 6 },
        { MC_XCP_CMD_DOWNLOAD, 16, 1, 2, 3, 4, 5, 6 },
        { MC_XCP_CMD_DOWNLOAD_NEXT, 10, 1, 2, 3, 4, 5, 6 },
        { MC_XCP_CMD_DOWNLOAD_NEXT, 4, 1, 2, 3, 4 },
        { MC_XCP_CMD_GET_ID, MC_XCP_ID_ASCII },
        { MC_XCP_CMD_GET_ID, MC_XCP_ID_EPK },
        { MC_XCP_CMD_GET_ID, MC_XCP_ID_A2L_NAME },
        { MC_XCP_CMD_GET_ID, 2u },
        { MC_XCP_CMD_SHORT_UPLOAD, 7, 0, 0, 0x3C, 0x91, 0, 0 },
        { MC_XCP_CMD_UPLOAD, 3 },
    };
    /* PGM: single commands (1 packet in 64, cut short or mutated), and the scripts' */
    static const mc_proto_byte_t pgmv[][8] = {
        { MC_XCP_CMD_PROGRAM_START },
        { MC_XCP_CMD_GET_PGM_PROCESSOR_INFO },
        { MC_XCP_CMD_GET_SECTOR_INFO, 0, 1 },
        { MC_XCP_CMD_GET_SECTOR_INFO, 1, 0 },
        { MC_XCP_CMD_SET_MTA, 0, 0, 0, 0xC0, 0x0F, 0x00, 0x21 },
        { MC_XCP_CMD_SET_MTA, 0, 0, 0, 0x00, 0x10, 0x06, 0x21 },
        { MC_XCP_CMD_PROGRAM_CLEAR, 0, 0, 0, 0x00, 0x01, 0, 0 },
        { MC_XCP_CMD_PROGRAM, 6, 'H', 'K', 'I', 'M', 1, 0 },
        { MC_XCP_CMD_PROGRAM, 20, 1, 2, 3, 4, 5, 6 },
        { MC_XCP_CMD_PROGRAM_NEXT, 14, 1, 2, 3, 4, 5, 6 },
        { MC_XCP_CMD_PROGRAM_VERIFY, 0, 2, 0, 0, 0, 0, 0 },
        { MC_XCP_CMD_PROGRAM_RESET },
    };
    /* DAQ: a configuration of two lists, sent in order (mutated) by the DAQ script; then the
     * queries, also among the single valid commands */
    static const mc_proto_byte_t daq[][8] = {
        { MC_XCP_CMD_START_STOP_SYNCH, 0 },
        { MC_XCP_CMD_FREE_DAQ },
        { MC_XCP_CMD_ALLOC_DAQ, 0, 2, 0 },
        { MC_XCP_CMD_ALLOC_ODT, 0, 0, 0, 3 },
        { MC_XCP_CMD_ALLOC_ODT, 0, 1, 0, 1 },
        { MC_XCP_CMD_ALLOC_ODT_ENTRY, 0, 0, 0, 0, 2 },
        { MC_XCP_CMD_ALLOC_ODT_ENTRY, 0, 0, 0, 1, 3 },
        { MC_XCP_CMD_ALLOC_ODT_ENTRY, 0, 1, 0, 0, 7 },
        { MC_XCP_CMD_SET_DAQ_LIST_MODE, 0x18, 0, 0, 0, 0, 1, 0 },
        { MC_XCP_CMD_SET_DAQ_LIST_MODE, 0x10, 1, 0, 0, 0, 2, 0 },
        { MC_XCP_CMD_SET_DAQ_PTR, 0, 0, 0, 0, 0 },
        { MC_XCP_CMD_WRITE_DAQ, 0xFF, 1, 0, 0x10, 0x90, 0, 0 },
        { MC_XCP_CMD_WRITE_DAQ, 0xFF, 1, 0, 0x3C, 0x91, 0, 0 },
        { MC_XCP_CMD_SET_DAQ_PTR, 0, 0, 0, 1, 0 },
        { MC_XCP_CMD_WRITE_DAQ, 0xFF, 4, 0, 0x00, 0x90, 0, 0 },
        { MC_XCP_CMD_WRITE_DAQ, 0xFF, 3, 0, 0x28, 0x91, 0, 0 },
        { MC_XCP_CMD_WRITE_DAQ, 0xFF, 1, 0, 0x30, 0x91, 0, 0 },
        { MC_XCP_CMD_SET_DAQ_PTR, 0, 1, 0, 0, 0 },
        { MC_XCP_CMD_WRITE_DAQ, 0xFF, 3, 0, 0x20, 0x91, 0, 0 },
        { MC_XCP_CMD_START_STOP_DAQ_LIST, 2, 0, 0 },
        { MC_XCP_CMD_START_STOP_DAQ_LIST, 1, 1, 0 },
        { MC_XCP_CMD_START_STOP_SYNCH, 1 },
        { MC_XCP_CMD_GET_DAQ_LIST_MODE, 0, 0, 0 },
        { MC_XCP_CMD_GET_DAQ_CLOCK },
        { MC_XCP_CMD_GET_DAQ_PROCESSOR_INFO },
        { MC_XCP_CMD_GET_DAQ_RESOLUTION_INFO },
        { MC_XCP_CMD_GET_DAQ_EVENT_INFO, 0, 0, 0 },
        { MC_XCP_CMD_DTO_CTR_PROPERTIES, 0, 0, 0, 0, 0, 0 },
    };
    mc_xcp_t x;
    mc_xcp_sxi_rx_t sx;
    unsigned long sxi_frames = 0, sxi_caught = 0, copies = 0;
    mc_proto_byte_t cto[8], res[MC_XCP_MAX_CTO];
    unsigned long n_total, k, answered = 0, positive = 0, errors = 0, uploads = 0, daq_ok = 0;
    uint32_t i, script = 0, dscript = 0, mta0, left0, block = 0, rep_n = 0, rep_r = 0;
    uint32_t pscript = 0, pblock = 0, pmutated = 0, pleft0, pstate0;
    unsigned long pgm_ok = 0, flashed = 0;
    mc_boot_flash_t pops;
    mc_proto_byte_t rep_cto[8], rep_res[MC_XCP_MAX_CTO];
    static mc_xcp_t before; /* the slave's state before a copied frame */
    pflash = (mc_proto_byte_t *)malloc(MC_BOOT_FLASH_BYTES);
    if (argc != 3 || mem == NULL || id == NULL || pflash == NULL) {
        fprintf(stderr, "usage: mc_xcp_fuzz N SEED\n");
        return 2;
    }
    n_total = strtoul(argv[1], NULL, 10);
    rng_state = (uint32_t)strtoul(argv[2], NULL, 10) | 1u;
    for (i = 0; i < WINDOW; i++) {
        mem[i] = (unsigned char)((i * 37u + 11u) & 0xFFu);
    }
    for (i = 0; i < ID_SIZE; i++) {
        id[i] = (char)('A' + (char)(i % 26u));
    }
    id[ID_NAME_OFF - 1u] = id[ID_EVENT_OFF - 1u] = 0;
    mc_xcp_init(&x, mem, WINDOW, BASE);
    mc_xcp_sxi_rx_reset(&sx);
    mc_xcp_calibration(&x, WR_OFF, WR_SIZE, fuzz_write, mem);
    mc_xcp_identification(&x, id, ID_SIZE, ID_ADDR);
    mc_xcp_daq_io(&x, fuzz_dto, fuzz_clock, 0);
    mc_xcp_daq_event_period(&x, MC_XCP_EVENT_VELOCITY_LOOP, UINT64_C(1000000000), 10000u);
    memset(pflash, 0xFF, MC_BOOT_FLASH_BYTES);
    pops.ctx = 0;
    pops.read = pgm_read;
    pops.erase = pgm_erase;
    pops.program = pgm_program;
    mc_boot_init(&pboot, &pops, MC_BOOT_TARGET_DSP);
    mc_xcp_pgm(&x, &pboot, pgm_busy, pgm_log, 0);
    pgm_image();
    fx = &x;
    fmem = mem;
    fid = id;
    for (k = 0; k < n_total; k++) {
        uint32_t n, r, kind = rnd() % 64u, pstart = script == 0u && dscript == 0u && rnd() % 4096u == 0u;
        kind = script > 0u ? 4u : (dscript > 0u || kind == 0u ? 5u : kind % 5u); /* a DAQ script 1 in 64 */
        pgm_busy_now = rnd() % 8u == 0u;
        if (pscript > 0u || pstart) { /* a PGM script: the image programmed, verified, committed */
            if (pscript == 0u) {
                pblock = rnd() % 2u;
                pmutated = 0;
            }
            pgm_busy_now = 0;
            n = pgm_script(pscript - (pscript > 0u ? 1u : 0u), pblock, cto);
            pscript = n > 0u ? pscript + (pscript > 0u ? 1u : 2u) : 0u;
            if (n > 0u && rnd() % 256u == 0u) {
                cto[rnd() % n] = (mc_proto_byte_t)(rnd() & 0xFFu);
                pmutated = 1u;
            }
            if (n == 0u) {
                continue;
            }
        } else if (script == 0u && dscript == 0u && rnd() % 64u == 0u) { /* a PGM command, cut short or with a byte changed */
            const mc_proto_byte_t *v = pgmv[rnd() % (uint32_t)(sizeof pgmv / sizeof pgmv[0])];
            n = 1u + rnd() % 8u;
            for (i = 0; i < 8u; i++) {
                cto[i] = v[i];
            }
            if (rnd() % 2u == 0u) {
                cto[1u + rnd() % 7u] = (mc_proto_byte_t)(rnd() & 0xFFu);
            }
        } else if (kind == 5u) { /* the DAQ configuration in order: entries around the window, modes, counts */
            const mc_proto_byte_t *v;
            if (dscript == 0u) {
                dscript = (uint32_t)(sizeof daq / sizeof daq[0]);
            }
            v = daq[sizeof daq / sizeof daq[0] - dscript];
            dscript--;
            n = 8u;
            for (i = 0; i < 8u; i++) {
                cto[i] = v[i];
            }
            if (cto[0] == MC_XCP_CMD_WRITE_DAQ && rnd() % 2u == 0u) {
                uint32_t a = BASE - 8u + rnd() % (WINDOW + 24u + ID_SIZE + 16u);
                cto[2] = (mc_proto_byte_t)(rnd() % 9u);
                mc_proto_put_u32(cto + 4, a);
            } else if (cto[0] == MC_XCP_CMD_SET_DAQ_LIST_MODE && rnd() % 4u == 0u) {
                cto[1] = (mc_proto_byte_t)(rnd() & 0xFFu);
                cto[6] = (mc_proto_byte_t)(rnd() % 4u);
            } else if (rnd() % 16u == 0u) {
                cto[1u + rnd() % 7u] = (mc_proto_byte_t)(rnd() & 0xFFu);
            }
        } else if (kind == 4u) { /* a calibration write: SET_MTA near the range (mostly on a word),
                                  * 6 + 2 bytes, or a block of 2 words: 16 = 6 + 6 + 4 (counts 16, 10, 4) */
            if (script == 0u) {
                block = rnd() % 2u;
                uint32_t a = BASE + WR_OFF - 16u + rnd() % (WR_SIZE + 32u);
                if (rnd() % 4u != 0u) {
                    a -= (a - BASE) % MC_XCP_WORD;
                }
                cto[0] = MC_XCP_CMD_SET_MTA;
                cto[1] = cto[2] = cto[3] = 0;
                mc_proto_put_u32(cto + 4, a);
                n = 8u;
                script = block ? 3u : 2u;
            } else {
                uint32_t cnt;
                if (block) {
                    static const uint32_t counts[3] = { 4u, 10u, 16u };
                    cnt = counts[script - 1u];
                    n = cnt < 6u ? cnt : 6u;
                    cto[0] = script == 3u ? MC_XCP_CMD_DOWNLOAD : MC_XCP_CMD_DOWNLOAD_NEXT;
                    if (rnd() % 16u == 0u) {
                        cnt = rnd() % 20u; /* a lost or copied packet: the count is not the slave's */
                    }
                } else {
                    n = cnt = script == 2u ? 6u : 2u;
                    cto[0] = MC_XCP_CMD_DOWNLOAD;
                }
                cto[1] = (mc_proto_byte_t)cnt;
                for (i = 0; i < n; i++) {
                    cto[2u + i] = (mc_proto_byte_t)(rnd() & 0xFFu);
                }
                if (rnd() % 8u == 0u) {
                    cto[2] = 0xEEu; /* refused by the callback */
                }
                n += 2u;
                script--;
            }
        } else if (kind == 0u) { /* random bytes */
            n = rnd() % 9u;
            for (i = 0; i < n; i++) {
                cto[i] = (mc_proto_byte_t)(rnd() & 0xFFu);
            }
        } else { /* a valid command, cut short or with bytes flipped, addresses near the window */
            const mc_proto_byte_t *v = rnd() % 4u != 0u ? valid[rnd() % (uint32_t)(sizeof valid / sizeof valid[0])]
                                                        : daq[rnd() % (uint32_t)(sizeof daq / sizeof daq[0])];
            n = 1u + rnd() % 8u;
            for (i = 0; i < 8u; i++) {
                cto[i] = v[i];
            }
            if (kind == 2u) {
                uint32_t a = BASE - 16u + rnd() % (WINDOW + 24u + ID_SIZE + 32u);
                cto[1] = (mc_proto_byte_t)(rnd() % 10u);
                cto[4] = (mc_proto_byte_t)(a & 0xFFu);
                cto[5] = (mc_proto_byte_t)((a >> 8) & 0xFFu);
            } else if (kind == 3u) {
                cto[rnd() % 8u] = (mc_proto_byte_t)(rnd() & 0xFFu);
            }
        }
        if (k % 5u == 4u) { /* a period of the event between commands */
            fctr = x.ev_ctr[0];
            mc_xcp_daq_event(&x, rnd() % 8u == 0u ? 1u : MC_XCP_EVENT_VELOCITY_LOOP, fts);
            fts += 100u;
            if (fbad != 0u) {
                fprintf(stderr, "packet %lu: a DTO differs from its configuration (0x%X)\n", k, (unsigned)fbad);
                return 1;
            }
        }
        if (n > 0u) {
            /* through XCP on SxI: the packet framed, one frame in 8 with a byte changed; an intact
             * frame comes out as it went in, a changed one whose LEN stayed never comes out (the
             * receiver starts afresh after each, as after the link's silence) */
            mc_proto_byte_t f[MC_XCP_SXI_MAX];
            uint32_t m = mc_xcp_sxi_frame((uint32_t)k & 0xFFFFu, cto, n, f), got_n = 0, got_ctr = 0, at = 0;
            uint32_t flip = rnd() % 8u == 0u;
            int32_t rr = 0;
            if (m != 4u + n + n % 2u + 2u) {
                fprintf(stderr, "packet %lu: SxI frame of %u bytes for %u\n", k, m, n);
                return 1;
            }
            if (flip) {
                at = rnd() % m;
                f[at] = (mc_proto_byte_t)((f[at] ^ (1u + rnd() % 255u)) & 0xFFu);
            }
            for (i = 0; i < m && rr == 0; i++) {
                rr = mc_xcp_sxi_rx_byte(&sx, f[i], &got_n, &got_ctr);
            }
            if (!flip) {
                uint32_t same = rr == 1 && got_n == n && got_ctr == ((uint32_t)k & 0xFFFFu);
                for (i = 0; same && i < n; i++) {
                    same = sx.buf[MC_XCP_SXI_HEADER + i] == cto[i];
                }
                if (!same) {
                    fprintf(stderr, "packet %lu: an intact SxI frame did not come out as sent\n", k);
                    return 1;
                }
                sxi_frames++;
            } else if (at >= 2u) {
                if (rr == 1) {
                    fprintf(stderr, "packet %lu: a changed SxI frame (byte %u) passed its checksum\n", k, at);
                    return 1;
                }
                sxi_caught++;
            }
            mc_xcp_sxi_rx_reset(&sx);
        }
        mta0 = x.mta;
        left0 = x.block_left;
        pleft0 = x.pgm_block_left;
        pstate0 = x.pgm_state;
        r = mc_xcp_command_ctr(&x, (uint32_t)k & 0xFFFFu, cto, n, res);
        if (n > 0u && cto[0] == MC_XCP_CMD_PROGRAM_START && x.connected && pgm_busy_now &&
            (r != 2u || res[1] != MC_XCP_ERR_GENERIC)) {
            fprintf(stderr, "packet %lu: PROGRAM_START while busy was not refused\n", k);
            return 1;
        }
        if (r > 0u && res[0] == MC_XCP_PID_RES && n > 0u && cto[0] >= MC_XCP_CMD_PROGRAM_VERIFY &&
            cto[0] <= MC_XCP_CMD_PROGRAM_START) {
            pgm_ok++;
        }
        if (mc_xcp_pgm_reset_due(&x)) { /* PROGRAM_RESET answered: the board restarts */
            uint32_t ran = pstate0 == 3u && pscript > 0u && !pmutated;
            mc_boot_init(&pboot, &pops, MC_BOOT_TARGET_DSP);
            mc_xcp_pgm(&x, &pboot, pgm_busy, pgm_log, 0);
            if (ran && (!mc_boot_running(&pboot)->valid ||
                        mc_boot_running(&pboot)->crc32 != mc_proto_get_u32(pfile + 20))) {
                fprintf(stderr, "packet %lu: the image programmed and committed does not run\n", k);
                return 1;
            }
            flashed += ran ? 1u : 0u;
        }
        if (n > 0u && cto[0] != MC_XCP_CMD_CONNECT && rnd() % 16u == 0u) {
            /* the same frame again (a retransmission): the same answer, the state unchanged */
            before = x;
            rep_n = n;
            for (i = 0; i < n; i++) {
                rep_cto[i] = cto[i];
            }
            rep_r = mc_xcp_command_ctr(&x, (uint32_t)k & 0xFFFFu, rep_cto, rep_n, rep_res);
            for (i = 0; i < rep_r && i < r && rep_res[i] == res[i]; i++) {
            }
            if (rep_r != r || i != r || memcmp(&before, &x, sizeof x) != 0) {
                fprintf(stderr, "packet %lu: a copied frame was executed again\n", k);
                return 1;
            }
            copies++;
        }
        if (x.n_lists > MC_XCP_DAQ_LISTS || x.n_odts > MC_XCP_DAQ_ODTS || x.n_entries > MC_XCP_DAQ_ENTRIES) {
            fprintf(stderr, "packet %lu: a DAQ pool overran\n", k);
            return 1;
        }
        if (r > 0u && res[0] == MC_XCP_PID_RES && n > 0u && cto[0] >= MC_XCP_CMD_ALLOC_ODT_ENTRY &&
            cto[0] <= MC_XCP_CMD_SET_DAQ_PTR) {
            daq_ok++;
        }
        if (r > 0u && n >= 2u && (cto[0] == MC_XCP_CMD_DOWNLOAD || cto[0] == MC_XCP_CMD_DOWNLOAD_NEXT) &&
            x.mta != (res[0] == MC_XCP_PID_RES ? mta0 + (cto[1] < 6u ? cto[1] : 6u) : mta0)) {
            fprintf(stderr, "packet %lu: DOWNLOAD moved the MTA wrongly\n", k);
            return 1;
        }
        if (n >= 2u && (cto[0] == MC_XCP_CMD_PROGRAM || cto[0] == MC_XCP_CMD_PROGRAM_NEXT) && x.connected &&
            x.mta != ((r == 0u || res[0] == MC_XCP_PID_RES) ? mta0 + (cto[1] < 6u ? cto[1] : 6u) : mta0)) {
            fprintf(stderr, "packet %lu: PROGRAM moved the MTA wrongly\n", k);
            return 1;
        }
        if (r > MC_XCP_MAX_CTO) {
            fprintf(stderr, "packet %lu: answer of %u bytes\n", k, r);
            return 1;
        }
        if (r == 0u) {
            continue;
        }
        answered++;
        if (res[0] == MC_XCP_PID_RES) {
            positive++;
            if (n > 0u && (cto[0] == MC_XCP_CMD_SHORT_UPLOAD || cto[0] == MC_XCP_CMD_UPLOAD)) {
                uint32_t a = x.mta - cto[1]; /* the MTA moved past the bytes read */
                int in_id = a >= ID_ADDR;
                uploads++;
                id_uploads += in_id ? 1u : 0u;
                for (i = 0; i < cto[1]; i++) {
                    if (res[1u + i] != (in_id ? (mc_proto_byte_t)id[a - ID_ADDR + i] : mem[a - BASE + i])) {
                        fprintf(stderr, "packet %lu: upload byte %u differs from the memory\n", k, i);
                        return 1;
                    }
                }
            }
            if (n > 0u && cto[0] == MC_XCP_CMD_GET_ID) {
                ids++;
                uint32_t name = cto[1] == MC_XCP_ID_A2L_NAME;
                names += name;
                if (r != 8u || res[1] != 0u || (cto[1] != MC_XCP_ID_ASCII && cto[1] != MC_XCP_ID_EPK && !name) ||
                    mc_proto_get_u32(res + 4) != (name ? ID_NAME_LEN : ID_EPK_LEN) ||
                    x.mta != ID_ADDR + (name ? ID_NAME_OFF : ID_EPK_OFF)) {
                    fprintf(stderr, "packet %lu: GET_ID does not name its identification string\n", k);
                    return 1;
                }
            }
            if (n > 0u && cto[0] == MC_XCP_CMD_GET_DAQ_EVENT_INFO &&
                (r != 7u || res[3] != ID_EVENT_LEN || x.mta != ID_ADDR + ID_EVENT_OFF)) {
                fprintf(stderr, "packet %lu: GET_DAQ_EVENT_INFO does not name the event\n", k);
                return 1;
            }
            names += n > 0u && cto[0] == MC_XCP_CMD_GET_DAQ_EVENT_INFO;
        } else if (res[0] == MC_XCP_PID_ERR && (r == 2u || (r == 3u && res[1] == MC_XCP_ERR_SEQUENCE))) {
            uint32_t pgm = cto[0] == MC_XCP_CMD_PROGRAM || cto[0] == MC_XCP_CMD_PROGRAM_NEXT;
            if (r == 3u && pgm && (res[2] != pleft0 || x.pgm_block_left != 0u)) {
                fprintf(stderr, "packet %lu: PGM's ERR_SEQUENCE names %u bytes for %u, or kept the block\n", k,
                        (unsigned)res[2], (unsigned)pleft0);
                return 1;
            }
            if (r == 3u && !pgm && (res[2] != left0 || x.block_left != 0u || x.stage_n != 0u)) {
                fprintf(stderr, "packet %lu: ERR_SEQUENCE names %u bytes for %u, or kept the block\n", k,
                        (unsigned)res[2], (unsigned)left0);
                return 1;
            }
            errors++;
        } else {
            fprintf(stderr, "packet %lu: answer PID 0x%02X\n", k, (unsigned)res[0]);
            return 1;
        }
    }
    if (refused != x.daq_overloads || dtos - refused != x.daq_dtos) {
        fprintf(stderr, "DTOs: %lu refused, %u overloads counted\n", refused, (unsigned)x.daq_overloads);
        return 1;
    }
    if (pgm_bad != 0u) {
        fprintf(stderr, "%lu erases or programs outside the bank that does not run, or records of no flash command\n",
                pgm_bad);
        return 1;
    }
    if (bad_calls != 0u) {
        fprintf(stderr, "%lu write callbacks outside whole words of the range\n", bad_calls);
        return 1;
    }
    printf("packets %lu answered %lu positive %lu errors %lu uploads %lu writes %lu ids %lu id_uploads %lu "
           "daq_ok %lu dtos %lu overloads %lu sxi_frames %lu sxi_caught %lu copies %lu pgm_ok %lu flashed %lu names %lu\n",
           n_total, answered, positive, errors, uploads, writes, ids, id_uploads, daq_ok, dtos, refused, sxi_frames,
           sxi_caught, copies, pgm_ok, flashed, names);
    free(mem);
    free(id);
    free(pflash);
    return 0;
}
