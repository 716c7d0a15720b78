/*
 * mc_xcp.c -- the XCP slave's command processor (see mc_xcp.h).
 */
#include "mc_xcp.h"

#if MC_XCP_DAQ_ODTS > 0x7Cu
#error "MC_XCP_DAQ_ODTS: absolute ODT numbers must stay below 0x7C (the overload flag is the PID's MSB)"
#endif
#if MC_XCP_BLOCK_MAX > MC_XCP_STAGE_MAX || MC_XCP_BLOCK_MAX % MC_XCP_WORD != 0u || MC_XCP_BLOCK_MAX > 0xFFu
#error "MC_XCP_MAX_BS: a block is staged whole, in whole words, and counted in a byte"
#endif
#if MC_XCP_DAQ_LISTS > 0xFFFFu || MC_XCP_DAQ_ENTRIES > 0xFFFFu
#error "MC_XCP_DAQ_LISTS / MC_XCP_DAQ_ENTRIES: counted in 16 bits"
#endif

/* FREE_DAQ: no list, ODT or entry allocated, nothing running */
static void mc_xcp_daq_free(mc_xcp_t *x)
{
    x->daq_seq = 0;
    x->n_lists = x->n_odts = x->n_entries = 0;
    x->ptr_list = x->ptr_odt = x->ptr_entry = x->ptr_valid = 0;
}

void mc_xcp_init(mc_xcp_t *x, const void *mem, uint32_t size, uint32_t base)
{
    uint32_t k;
    x->connected = 0;
    x->mta = base;
    x->base = base;
    x->size = size;
    x->mem = mem;
    x->wr_off = x->wr_size = 0;
    x->write = 0;
    x->ctx = 0;
    x->stage_addr = x->stage_n = x->block_left = 0;
    x->done_addr = x->done_n = 0;
    x->rec_ctr = x->rec_n = x->rec_res_n = 0;
    x->id = 0;
    x->id_size = x->id_addr = 0;
    x->dto = 0;
    x->clock = 0;
    x->daq_ctx = 0;
    for (k = 0; k < MC_XCP_DAQ_EVENTS; k++) {
        x->ev_cycle[k] = x->ev_unit[k] = x->ev_ctr[k] = 0;
    }
    x->overload_pending = x->daq_overloads = x->daq_dtos = 0;
    mc_xcp_daq_free(x);
    x->boot = 0;
    x->busy = 0;
    x->pgm_log = 0;
    x->pgm_ctx = 0;
    x->pgm_state = x->pgm_block_left = x->pgm_reset = 0;
}

void mc_xcp_identification(mc_xcp_t *x, const char *id, uint32_t size, uint32_t addr)
{
    x->id = id;
    x->id_size = id != 0 ? size : 0u;
    x->id_addr = addr;
}

/* 1 if [a, a + n) lies wholly in the identification region (n > 0) */
static uint32_t mc_xcp_in_id(const mc_xcp_t *x, uint32_t a, uint32_t n)
{
    uint32_t off = a - x->id_addr; /* modular, as the window's offset */
    return (x->id_size > 0u && off < x->id_size && n <= x->id_size - off) ? 1u : 0u;
}

/* String k of the identification (mc_xcp.h: NUL-terminated strings back to back): 1 and its
 * byte offset and length without the NUL, or 0 when the region holds fewer strings */
static uint32_t mc_xcp_id_string(const mc_xcp_t *x, uint32_t k, uint32_t *off, uint32_t *len)
{
    uint32_t i, start = 0;
    for (i = 0; i <= x->id_size; i++) {
        if (i == x->id_size || (x->id[i] & 0xFF) == 0) {
            if (k == 0u) {
                *off = start;
                *len = i - start;
                return i > start || i < x->id_size ? 1u : 0u; /* a region's end is no empty string */
            }
            if (i == x->id_size) {
                return 0;
            }
            k--;
            start = i + 1u;
        }
    }
    return 0;
}

/* GET_ID's and GET_DAQ_EVENT_INFO's transfer: identification string k's length (at most max) and
 * the MTA set to it for UPLOAD; 0 and the MTA unchanged when there is no such string, or an
 * empty or longer one */
static uint32_t mc_xcp_id_mta(mc_xcp_t *x, uint32_t k, uint32_t max)
{
    uint32_t off, len;
    if (!mc_xcp_id_string(x, k, &off, &len) || len == 0u || len > max) {
        return 0;
    }
    x->mta = x->id_addr + off;
    return len;
}

void mc_xcp_calibration(mc_xcp_t *x, uint32_t wr_off, uint32_t wr_size, mc_xcp_write_fn write, void *ctx)
{
    if (wr_off > x->size) {
        wr_off = x->size;
    }
    if (wr_size > x->size - wr_off) {
        wr_size = x->size - wr_off;
    }
    x->wr_off = wr_off;
    x->wr_size = write != 0 ? wr_size - wr_size % MC_XCP_WORD : 0u;
    x->write = write;
    x->ctx = ctx;
    x->stage_n = x->block_left = x->done_n = 0;
}

static uint32_t mc_xcp_err(mc_proto_byte_t *res, uint32_t code)
{
    res[0] = MC_XCP_PID_ERR;
    res[1] = (mc_proto_byte_t)code;
    return 2u;
}

/* n bytes from XCP address a into res + 1 (the window's or the identification's bytes, masked to
 * 8 bits); the response length, or an error when [a, a + n) lies in neither or n does not fit
 * one CTO */
/* Where [a, a + n) is readable (n > 0): 1 and *id, *off (the window, id 0, at byte *off; the
 * identification, id 1), or 0 when it lies wholly in neither.  The one rule for reads: UPLOAD,
 * SHORT_UPLOAD and the ODT entries of DAQ. */
static uint32_t mc_xcp_locate(const mc_xcp_t *x, uint32_t a, uint32_t n, uint32_t *id, uint32_t *off)
{
    uint32_t o = a - x->base; /* modular: an address below base is a huge offset */
    if (o < x->size && n <= x->size - o) {
        *id = 0;
        *off = o;
        return 1u;
    }
    if (mc_xcp_in_id(x, a, n)) {
        *id = 1u;
        *off = a - x->id_addr;
        return 1u;
    }
    return 0;
}

/* n readable bytes (mc_xcp_locate's region and offset) into out, masked to 8 bits */
static void mc_xcp_copy(const mc_xcp_t *x, uint32_t id, uint32_t off, uint32_t n, mc_proto_byte_t *out)
{
    const unsigned char *m = id != 0u ? (const unsigned char *)x->id : (const unsigned char *)x->mem;
    uint32_t i;
    for (i = 0; i < n; i++) {
        out[i] = (mc_proto_byte_t)(m[off + i] & 0xFFu);
    }
}

static uint32_t mc_xcp_read(const mc_xcp_t *x, uint32_t a, uint32_t n, mc_proto_byte_t *res)
{
    uint32_t id, off;
    if (n == 0u || n > MC_XCP_MAX_CTO - 1u) {
        return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
    }
    if (!mc_xcp_locate(x, a, n, &id, &off)) {
        return mc_xcp_err(res, MC_XCP_ERR_ACCESS_DENIED);
    }
    res[0] = MC_XCP_PID_RES;
    mc_xcp_copy(x, id, off, n, res + 1);
    return 1u + n;
}

/* ERR_SEQUENCE in block mode: the block dropped; byte 2 the count the slave expected (0: no
 * block open) */
static uint32_t mc_xcp_block_err(mc_xcp_t *x, mc_proto_byte_t *res)
{
    res[0] = MC_XCP_PID_ERR;
    res[1] = (mc_proto_byte_t)MC_XCP_ERR_SEQUENCE;
    res[2] = (mc_proto_byte_t)x->block_left;
    x->stage_n = x->block_left = 0;
    return 3u;
}

/* 0 when [mta, mta + n) may be written (inside the calibration range), else its error */
static uint32_t mc_xcp_writable(const mc_xcp_t *x, uint32_t n)
{
    uint32_t off = x->mta - x->base; /* modular, as in mc_xcp_read */
    uint32_t woff = off - x->wr_off;
    if (off >= x->size || n > x->size - off) {
        /* the identification is readable, never writable */
        return mc_xcp_in_id(x, x->mta, n) ? MC_XCP_ERR_WRITE_PROTECTED : MC_XCP_ERR_ACCESS_DENIED;
    }
    if (x->wr_size == 0u || off < x->wr_off || woff >= x->wr_size || n > x->wr_size - woff) {
        return MC_XCP_ERR_WRITE_PROTECTED;
    }
    return 0;
}

/* DOWNLOAD (next 0) or DOWNLOAD_NEXT (next 1) of cto[2 ..) at the MTA (see mc_xcp.h: staged
 * whole words, master block mode, the repeat of a write's completing DOWNLOAD); 0: no answer
 * (a block continues) */
static uint32_t mc_xcp_download(mc_xcp_t *x, uint32_t next, const mc_proto_byte_t *cto, uint32_t n,
                                mc_proto_byte_t *res)
{
    uint32_t cnt, len, start, have, i, e, block, inblock, done = x->done_n;
    x->done_n = 0; /* remembered only until the next DOWNLOAD (but its repeat) */
    if (n < 2u) {
        return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
    }
    cnt = cto[1] & 0xFFu; /* DOWNLOAD: the bytes of the write (a block's whole); NEXT: the rest */
    len = cnt < MC_XCP_MAX_CTO - 2u ? cnt : MC_XCP_MAX_CTO - 2u; /* the bytes in this packet */
    if (cnt == 0u) {
        return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
    }
    if (n < 2u + len) {
        return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
    }
    if (next || x->block_left > 0u) {
        /* inside a block: DOWNLOAD_NEXT with the count still expected, or a standard DOWNLOAD
         * carrying exactly the rest (pyxcp's push) */
        if (x->block_left == 0u || cnt != x->block_left || (!next && cnt > MC_XCP_MAX_CTO - 2u)) {
            return mc_xcp_block_err(x, res);
        }
        have = x->stage_n;
        start = x->stage_addr;
    } else {
        block = cnt > MC_XCP_MAX_CTO - 2u;
        if (block && (cnt % MC_XCP_WORD != 0u || cnt > MC_XCP_BLOCK_MAX)) {
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
        }
        e = mc_xcp_writable(x, cnt);
        if (e != 0u) {
            return mc_xcp_err(res, e);
        }
        /* a continuation of the stage, or a new write (which must start on a word) */
        have = (!block && x->stage_n > 0u && x->mta == x->stage_addr + x->stage_n) ? x->stage_n : 0u;
        if (have == 0u && (x->mta - x->base - x->wr_off) % MC_XCP_WORD != 0u) {
            /* inside a word: a new write cannot start here, the repeat of the last write's
             * completing DOWNLOAD can (answered, not applied again) */
            if (!block && done == len && x->mta == x->done_addr) {
                for (i = 0; i < len && x->done[i] == (cto[2u + i] & 0xFFu); i++) {
                }
                if (i == len) {
                    x->done_n = done; /* a second repeat is the same */
                    x->mta += len;
                    res[0] = MC_XCP_PID_RES;
                    return 1u;
                }
            }
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
        }
        if (len > MC_XCP_STAGE_MAX - have) {
            return mc_xcp_err(res, MC_XCP_ERR_MEMORY_OVERFLOW);
        }
        start = have > 0u ? x->stage_addr : x->mta;
        if (block) { /* a new write of cnt bytes: what was staged before is dropped */
            x->stage_addr = start;
            x->stage_n = 0;
            x->block_left = cnt;
        }
    }
    /* bytes past stage_n count only once accepted: a refusal leaves the stage as it was */
    for (i = 0; i < len; i++) {
        x->stage[have + i] = (unsigned char)(cto[2u + i] & 0xFFu);
    }
    inblock = x->block_left > 0u;
    if (inblock) {
        x->block_left -= len;
        if (x->block_left > 0u) { /* not the last packet: staged, not answered */
            x->stage_n = have + len;
            x->mta += len;
            return 0;
        }
    }
    if ((have + len) % MC_XCP_WORD == 0u) {
        e = x->write(x->ctx, start - x->base, x->stage, have + len);
        if (e != 0u) {
            if (inblock) {
                x->stage_n = 0; /* a refused block is dropped whole */
            }
            return mc_xcp_err(res, e);
        }
        x->stage_n = 0;
        x->done_addr = x->mta; /* this DOWNLOAD completed the write: a repeat is recognised */
        x->done_n = len;
        for (i = 0; i < len; i++) {
            x->done[i] = (unsigned char)(cto[2u + i] & 0xFFu);
        }
    } else {
        x->stage_addr = start;
        x->stage_n = have + len;
    }
    x->mta += len;
    res[0] = MC_XCP_PID_RES;
    return 1u;
}

/* --- DAQ ------------------------------------------------------------------------------------ */

void mc_xcp_daq_io(mc_xcp_t *x, mc_xcp_dto_fn dto, mc_xcp_clock_fn clock, void *ctx)
{
    x->dto = dto;
    x->clock = clock;
    x->daq_ctx = ctx;
    mc_xcp_daq_free(x);
}

void mc_xcp_daq_event_period(mc_xcp_t *x, uint32_t event, uint64_t num, uint64_t den)
{
    /* XCP's time units (UNIT_1NS = 0 ... UNIT_1S = 9) in ns; the period is num / den ns */
    static const uint32_t unit_ns[10] = { 1u, 10u, 100u, 1000u, 10000u, 100000u, 1000000u, 10000000u,
                                          100000000u, 1000000000u };
    uint32_t u, cycle = 0, unit = 0;
    if (event >= MC_XCP_DAQ_EVENTS) {
        return;
    }
    if (num > 0u && den > 0u && den <= UINT64_C(0xFFFFFFFF)) {
        for (u = 0; u < 10u && cycle == 0u; u++) { /* a whole cycle in the finest unit */
            uint64_t d = den * unit_ns[u];
            if (num % d == 0u && num / d <= 255u) {
                cycle = (uint32_t)(num / d);
                unit = u;
            }
        }
        for (u = 0; u < 10u && cycle == 0u; u++) { /* else the first unit it fits, rounded half up */
            uint64_t d = den * unit_ns[u];
            if ((num + 254u) / 255u <= d) {
                uint64_t c = (2u * num + d) / (2u * d);
                cycle = c > 0u ? (uint32_t)c : 1u;
                unit = u;
            }
        }
        if (cycle == 0u) {
            cycle = 255u;
            unit = 9u;
        }
    }
    x->ev_cycle[event] = cycle;
    x->ev_unit[event] = unit;
}

static uint32_t mc_xcp_daq_running(const mc_xcp_t *x)
{
    uint32_t l;
    for (l = 0; l < x->n_lists; l++) {
        if (x->list[l].running) {
            return 1u;
        }
    }
    return 0;
}

/* bytes of ODT o (relative number j of list l) in its DTO: the PID, in the first ODT the
 * counter and timestamp of mode, its entries */
static uint32_t mc_xcp_odt_bytes(const mc_xcp_t *x, uint32_t o, uint32_t j, uint32_t mode)
{
    uint32_t n = 1u, e;
    if (j == 0u) {
        n += (mode & MC_XCP_DAQ_MODE_DTO_CTR) != 0u ? 1u : 0u;
        n += (mode & MC_XCP_DAQ_MODE_TIMESTAMP) != 0u ? MC_XCP_TIMESTAMP_SIZE : 0u;
    }
    for (e = 0; e < x->odt[o].n_entries; e++) {
        n += x->entry[x->odt[o].first_entry + e].size;
    }
    return n;
}

static uint32_t mc_xcp_ok(mc_proto_byte_t *res)
{
    res[0] = MC_XCP_PID_RES;
    return 1u;
}

/* FREE_DAQ, ALLOC_DAQ, ALLOC_ODT, ALLOC_ODT_ENTRY (cto[0] = cmd; n checked by the caller) */
static uint32_t mc_xcp_daq_alloc(mc_xcp_t *x, uint32_t cmd, const mc_proto_byte_t *cto, mc_proto_byte_t *res)
{
    uint32_t l, count, k;
    if (cmd == MC_XCP_CMD_FREE_DAQ) {
        mc_xcp_daq_free(x); /* stops every list: nothing is left to run */
        return mc_xcp_ok(res);
    }
    if (mc_xcp_daq_running(x)) {
        return mc_xcp_err(res, MC_XCP_ERR_DAQ_ACTIVE);
    }
    if (cmd == MC_XCP_CMD_ALLOC_DAQ) {
        count = mc_proto_get_u16(cto + 2);
        if (x->daq_seq > 1u) {
            return mc_xcp_err(res, MC_XCP_ERR_SEQUENCE);
        }
        if (count > MC_XCP_DAQ_LISTS - x->n_lists) {
            return mc_xcp_err(res, MC_XCP_ERR_MEMORY_OVERFLOW);
        }
        for (l = x->n_lists; l < x->n_lists + count; l++) {
            mc_xcp_daq_list_t *d = &x->list[l];
            d->first_odt = d->n_odts = 0;
            d->mode = 0;
            d->event = MC_XCP_DAQ_EVENTS;
            d->prescaler = 1u;
            d->priority = d->presc_count = d->selected = d->running = 0;
        }
        x->n_lists += count;
        x->daq_seq = 1u;
        return mc_xcp_ok(res);
    }
    l = mc_proto_get_u16(cto + 2);
    count = cto[cmd == MC_XCP_CMD_ALLOC_ODT ? 4 : 5] & 0xFFu;
    if (cmd == MC_XCP_CMD_ALLOC_ODT) {
        if (x->daq_seq != 1u && x->daq_seq != 2u) {
            return mc_xcp_err(res, MC_XCP_ERR_SEQUENCE);
        }
        if (l >= x->n_lists) {
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
        }
        if (x->list[l].n_odts > 0u) {
            return mc_xcp_err(res, MC_XCP_ERR_SEQUENCE); /* one ALLOC_ODT per list: its ODTs adjacent */
        }
        if (count > MC_XCP_DAQ_ODTS - x->n_odts) {
            return mc_xcp_err(res, MC_XCP_ERR_MEMORY_OVERFLOW);
        }
        for (k = x->n_odts; k < x->n_odts + count; k++) {
            x->odt[k].first_entry = x->odt[k].n_entries = 0;
        }
        x->list[l].first_odt = x->n_odts;
        x->list[l].n_odts = count;
        x->n_odts += count;
        x->daq_seq = 2u;
        return mc_xcp_ok(res);
    }
    /* ALLOC_ODT_ENTRY */
    if (x->daq_seq != 2u && x->daq_seq != 3u) {
        return mc_xcp_err(res, MC_XCP_ERR_SEQUENCE);
    }
    k = cto[4] & 0xFFu; /* relative ODT */
    if (l >= x->n_lists || k >= x->list[l].n_odts || count > MC_XCP_ODT_ENTRY_MAX) {
        return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE); /* more entries than an ODT has bytes */
    }
    k += x->list[l].first_odt;
    if (x->odt[k].n_entries > 0u) {
        return mc_xcp_err(res, MC_XCP_ERR_SEQUENCE);
    }
    if (count > MC_XCP_DAQ_ENTRIES - x->n_entries) {
        return mc_xcp_err(res, MC_XCP_ERR_MEMORY_OVERFLOW);
    }
    x->odt[k].first_entry = x->n_entries;
    x->odt[k].n_entries = count;
    for (l = x->n_entries; l < x->n_entries + count; l++) {
        x->entry[l].off = x->entry[l].size = x->entry[l].id = 0;
    }
    x->n_entries += count;
    x->daq_seq = 3u;
    return mc_xcp_ok(res);
}

/* SET_DAQ_PTR and WRITE_DAQ */
static uint32_t mc_xcp_daq_write(mc_xcp_t *x, uint32_t cmd, const mc_proto_byte_t *cto, mc_proto_byte_t *res)
{
    uint32_t l, o, e, size, id = 0, off = 0, before, after;
    mc_xcp_daq_list_t *d;
    if (cmd == MC_XCP_CMD_SET_DAQ_PTR) {
        l = mc_proto_get_u16(cto + 2);
        o = cto[4] & 0xFFu;
        e = cto[5] & 0xFFu;
        if (l >= x->n_lists || o >= x->list[l].n_odts || e >= x->odt[x->list[l].first_odt + o].n_entries) {
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
        }
        if (x->list[l].running) {
            return mc_xcp_err(res, MC_XCP_ERR_DAQ_ACTIVE);
        }
        x->ptr_list = l;
        x->ptr_odt = o;
        x->ptr_entry = e;
        x->ptr_valid = 1u;
        return mc_xcp_ok(res);
    }
    /* WRITE_DAQ: the entry the pointer names (it moves on to the next entry of the same ODT) */
    if (!x->ptr_valid || x->ptr_list >= x->n_lists) {
        return mc_xcp_err(res, MC_XCP_ERR_SEQUENCE);
    }
    d = &x->list[x->ptr_list];
    o = d->first_odt + x->ptr_odt;
    if (x->ptr_entry >= x->odt[o].n_entries) {
        return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE); /* past the ODT's last entry */
    }
    if (d->running) {
        return mc_xcp_err(res, MC_XCP_ERR_DAQ_ACTIVE);
    }
    size = cto[2] & 0xFFu;
    if ((cto[1] & 0xFFu) != 0xFFu || (cto[3] & 0xFFu) != 0u || size > MC_XCP_ODT_ENTRY_MAX) {
        return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE); /* no bit entries, one address space */
    }
    if (size > 0u && !mc_xcp_locate(x, mc_proto_get_u32(cto + 4), size, &id, &off)) {
        return mc_xcp_err(res, MC_XCP_ERR_ACCESS_DENIED);
    }
    e = x->odt[o].first_entry + x->ptr_entry;
    before = mc_xcp_odt_bytes(x, o, x->ptr_odt, d->mode);
    after = before - x->entry[e].size + size;
    if (after > MC_XCP_MAX_DTO) {
        return mc_xcp_err(res, MC_XCP_ERR_DAQ_CONFIG); /* the ODT would not fit one DTO */
    }
    x->entry[e].off = off;
    x->entry[e].size = size;
    x->entry[e].id = id;
    x->ptr_entry++;
    return mc_xcp_ok(res);
}

/* SET_DAQ_LIST_MODE, GET_DAQ_LIST_MODE, START_STOP_DAQ_LIST, START_STOP_SYNCH */
static uint32_t mc_xcp_daq_mode(mc_xcp_t *x, uint32_t cmd, const mc_proto_byte_t *cto, mc_proto_byte_t *res)
{
    uint32_t l, mode, event, presc;
    mc_xcp_daq_list_t *d;
    if (cmd == MC_XCP_CMD_START_STOP_SYNCH) {
        mode = cto[1] & 0xFFu;
        if (mode > 3u) {
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
        }
        for (l = 0; l < x->n_lists && mode != 3u; l++) { /* 3: prepare, nothing to do here */
            d = &x->list[l];
            if (mode == 0u || (mode == 2u && d->selected)) {
                d->running = 0;
            } else if (mode == 1u && d->selected) {
                d->running = 1u;
                d->presc_count = d->prescaler - 1u; /* sampled at the next period */
            }
            d->selected = 0; /* the selection is used up (but by a prepare) */
        }
        return mc_xcp_ok(res);
    }
    l = mc_proto_get_u16(cto + 2);
    if (l >= x->n_lists) {
        return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
    }
    d = &x->list[l];
    if (cmd == MC_XCP_CMD_GET_DAQ_LIST_MODE) {
        res[0] = MC_XCP_PID_RES;
        res[1] = (mc_proto_byte_t)(d->mode | (d->selected ? MC_XCP_DAQ_MODE_SELECTED : 0u) |
                                   (d->running ? MC_XCP_DAQ_MODE_RUNNING : 0u));
        mc_proto_put_u16(res + 2, 0);
        mc_proto_put_u16(res + 4, d->event < MC_XCP_DAQ_EVENTS ? d->event : 0u);
        res[6] = (mc_proto_byte_t)d->prescaler;
        res[7] = (mc_proto_byte_t)d->priority;
        return 8u;
    }
    if (cmd == MC_XCP_CMD_START_STOP_DAQ_LIST) {
        mode = cto[1] & 0xFFu;
        if (mode > 2u) {
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
        }
        if (mode != 0u && (d->event >= MC_XCP_DAQ_EVENTS || d->n_odts == 0u)) {
            return mc_xcp_err(res, MC_XCP_ERR_DAQ_CONFIG); /* no event set, or nothing to send */
        }
        if (mode == 0u) {
            d->running = d->selected = 0;
        } else if (mode == 1u) {
            d->running = 1u;
            d->presc_count = d->prescaler - 1u;
        } else {
            d->selected = 1u;
        }
        res[0] = MC_XCP_PID_RES;
        res[1] = (mc_proto_byte_t)d->first_odt; /* FIRST_PID: absolute ODT numbers */
        return 2u;
    }
    /* SET_DAQ_LIST_MODE */
    mode = cto[1] & 0xFFu;
    event = mc_proto_get_u16(cto + 4);
    presc = cto[6] & 0xFFu;
    if (d->running) {
        return mc_xcp_err(res, MC_XCP_ERR_DAQ_ACTIVE);
    }
    /* DAQ direction only: no alternating display, STIM or PID_OFF; no bits the standard reserves */
    if ((mode & ~(MC_XCP_DAQ_MODE_DTO_CTR | MC_XCP_DAQ_MODE_TIMESTAMP)) != 0u || event >= MC_XCP_DAQ_EVENTS ||
        presc == 0u) {
        return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
    }
    if (d->n_odts > 0u && mc_xcp_odt_bytes(x, d->first_odt, 0, mode) > MC_XCP_MAX_DTO) {
        return mc_xcp_err(res, MC_XCP_ERR_DAQ_CONFIG); /* counter + timestamp no longer fit */
    }
    d->mode = mode;
    d->event = event;
    d->prescaler = presc;
    d->priority = cto[7] & 0xFFu; /* every list is sent in its period: the priority orders nothing */
    return mc_xcp_ok(res);
}

/* GET_DAQ_CLOCK, GET_DAQ_PROCESSOR_INFO, GET_DAQ_RESOLUTION_INFO, GET_DAQ_EVENT_INFO,
 * DTO_CTR_PROPERTIES */
static uint32_t mc_xcp_daq_info(mc_xcp_t *x, uint32_t cmd, const mc_proto_byte_t *cto, mc_proto_byte_t *res)
{
    uint32_t ev;
    res[0] = MC_XCP_PID_RES;
    switch (cmd) {
    case MC_XCP_CMD_GET_DAQ_CLOCK:
        res[1] = 0;
        res[2] = 0;    /* TRIGGER_INFO */
        res[3] = 0x01; /* PAYLOAD_FMT: the slave's clock as a DWORD (the legacy format) */
        mc_proto_put_u32(res + 4, x->clock != 0 ? x->clock(x->daq_ctx) : 0u);
        return 8u;
    case MC_XCP_CMD_GET_DAQ_PROCESSOR_INFO:
        /* dynamic, prescaler, timestamps, overload in the PID's MSB */
        res[1] = 0x01u | 0x02u | 0x10u | 0x40u;
        mc_proto_put_u16(res + 2, x->n_lists); /* MAX_DAQ = MIN_DAQ + DAQ_COUNT (dynamic) */
        mc_proto_put_u16(res + 4, MC_XCP_DAQ_EVENTS);
        res[6] = 0;     /* MIN_DAQ: no predefined lists */
        res[7] = 0x30u; /* absolute ODT numbers, one address extension for all, OM_DEFAULT */
        return 8u;
    case MC_XCP_CMD_GET_DAQ_RESOLUTION_INFO:
        res[1] = 1u; /* granularity of a DAQ entry: a byte */
        res[2] = (mc_proto_byte_t)MC_XCP_ODT_ENTRY_MAX;
        res[3] = 1u;
        res[4] = 0; /* no STIM */
        res[5] = (mc_proto_byte_t)((3u << 4) | MC_XCP_TIMESTAMP_SIZE); /* UNIT_1US, 4 bytes, not fixed */
        mc_proto_put_u16(res + 6, 1u);                                 /* ticks per unit */
        return 8u;
    default: /* GET_DAQ_EVENT_INFO, DTO_CTR_PROPERTIES: an event channel */
        ev = mc_proto_get_u16(cto + 2);
        if (ev >= MC_XCP_DAQ_EVENTS) {
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
        }
        if (cmd == MC_XCP_CMD_DTO_CTR_PROPERTIES) {
            /* the event has a cycle counter that DTO_CTR inserts; nothing is modifiable (the
             * MODIFIER is ignored: the answer shows every property fixed) */
            res[1] = 0x80u | 0x10u | 0x04u | 0x02u | 0x01u;
            mc_proto_put_u16(res + 2, ev);
            res[4] = 0; /* INSERT_COUNTER: the event's own */
            return 5u;
        }
        res[1] = 0x04u | 0x80u; /* DAQ lists; consistent per event: all its lists sampled in one step */
        res[2] = (mc_proto_byte_t)MC_XCP_DAQ_LISTS;
        res[3] = (mc_proto_byte_t)mc_xcp_id_mta(x, MC_XCP_IDS_EVENT0 + ev, 0xFFu); /* the name, by UPLOAD */
        res[4] = (mc_proto_byte_t)x->ev_cycle[ev];
        res[5] = (mc_proto_byte_t)x->ev_unit[ev];
        res[6] = 0; /* priority */
        return 7u;
    }
}

/* the DAQ commands: their minimum lengths, and ERR_CMD_UNKNOWN while DAQ is not open; 0 for a
 * command that is not one */
static uint32_t mc_xcp_daq_command(mc_xcp_t *x, uint32_t cmd, const mc_proto_byte_t *cto, uint32_t n,
                                   mc_proto_byte_t *res, uint32_t *len)
{
    uint32_t need;
    switch (cmd) {
    case MC_XCP_CMD_FREE_DAQ:
    case MC_XCP_CMD_GET_DAQ_CLOCK:
    case MC_XCP_CMD_GET_DAQ_PROCESSOR_INFO:
    case MC_XCP_CMD_GET_DAQ_RESOLUTION_INFO: need = 1u; break;
    case MC_XCP_CMD_START_STOP_SYNCH: need = 2u; break;
    case MC_XCP_CMD_ALLOC_DAQ:
    case MC_XCP_CMD_GET_DAQ_LIST_MODE:
    case MC_XCP_CMD_START_STOP_DAQ_LIST:
    case MC_XCP_CMD_GET_DAQ_EVENT_INFO: need = 4u; break;
    case MC_XCP_CMD_ALLOC_ODT: need = 5u; break;
    case MC_XCP_CMD_SET_DAQ_PTR:
    case MC_XCP_CMD_ALLOC_ODT_ENTRY: need = 6u; break;
    case MC_XCP_CMD_DTO_CTR_PROPERTIES: need = 7u; break;
    case MC_XCP_CMD_WRITE_DAQ:
    case MC_XCP_CMD_SET_DAQ_LIST_MODE: need = 8u; break;
    default: return 0;
    }
    if (x->dto == 0) {
        *len = mc_xcp_err(res, MC_XCP_ERR_CMD_UNKNOWN);
    } else if (n < need) {
        *len = mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
    } else if (cmd == MC_XCP_CMD_FREE_DAQ || cmd == MC_XCP_CMD_ALLOC_DAQ || cmd == MC_XCP_CMD_ALLOC_ODT ||
               cmd == MC_XCP_CMD_ALLOC_ODT_ENTRY) {
        *len = mc_xcp_daq_alloc(x, cmd, cto, res);
    } else if (cmd == MC_XCP_CMD_SET_DAQ_PTR || cmd == MC_XCP_CMD_WRITE_DAQ) {
        *len = mc_xcp_daq_write(x, cmd, cto, res);
    } else if (cmd == MC_XCP_CMD_SET_DAQ_LIST_MODE || cmd == MC_XCP_CMD_GET_DAQ_LIST_MODE ||
               cmd == MC_XCP_CMD_START_STOP_DAQ_LIST || cmd == MC_XCP_CMD_START_STOP_SYNCH) {
        *len = mc_xcp_daq_mode(x, cmd, cto, res);
    } else {
        *len = mc_xcp_daq_info(x, cmd, cto, res);
    }
    return 1u;
}

void mc_xcp_daq_event(mc_xcp_t *x, uint32_t event, uint32_t timestamp)
{
    mc_proto_byte_t dto[MC_XCP_MAX_DTO];
    uint32_t l, j, e, ctr;
    if (event >= MC_XCP_DAQ_EVENTS) {
        return;
    }
    ctr = x->ev_ctr[event]++ & 0xFFu; /* this period's number: counts every period, DAQ or not */
    if (x->dto == 0 || !x->connected) {
        return;
    }
    for (l = 0; l < x->n_lists; l++) {
        mc_xcp_daq_list_t *d = &x->list[l];
        if (!d->running || d->event != event || ++d->presc_count < d->prescaler) {
            continue;
        }
        d->presc_count = 0;
        for (j = 0; j < d->n_odts; j++) {
            const mc_xcp_odt_t *o = &x->odt[d->first_odt + j];
            uint32_t n = 1u;
            dto[0] = (mc_proto_byte_t)((d->first_odt + j) | (x->overload_pending ? MC_XCP_PID_OVERLOAD : 0u));
            if (j == 0u && (d->mode & MC_XCP_DAQ_MODE_DTO_CTR) != 0u) {
                dto[n++] = (mc_proto_byte_t)ctr;
            }
            if (j == 0u && (d->mode & MC_XCP_DAQ_MODE_TIMESTAMP) != 0u) {
                mc_proto_put_u32(dto + n, timestamp);
                n += MC_XCP_TIMESTAMP_SIZE;
            }
            for (e = 0; e < o->n_entries; e++) { /* WRITE_DAQ kept the sum within MAX_DTO */
                const mc_xcp_odt_entry_t *en = &x->entry[o->first_entry + e];
                mc_xcp_copy(x, en->id, en->off, en->size, dto + n);
                n += en->size;
            }
            if (x->dto(x->daq_ctx, dto, n)) {
                x->overload_pending = 0;
                x->daq_dtos++;
            } else {
                x->overload_pending = 1u;
                x->daq_overloads++;
            }
        }
    }
}

/* --- PGM: the bootloader's commands behind XCP's (mc_xcp.h) --------------------------------- */

void mc_xcp_pgm(mc_xcp_t *x, mc_boot_t *boot, mc_xcp_busy_fn busy, mc_xcp_pgm_log_fn log, void *ctx)
{
    x->boot = boot;
    x->busy = busy;
    x->pgm_log = log;
    x->pgm_ctx = ctx;
    x->pgm_state = x->pgm_block_left = x->pgm_reset = 0;
}

uint32_t mc_xcp_pgm_reset_due(mc_xcp_t *x)
{
    uint32_t r = x->pgm_reset;
    x->pgm_reset = 0;
    return r;
}

/* the sector to program: the bank that does not run, the one flash_begin stages (mc_boot.c) */
static uint32_t mc_xcp_pgm_stage(const mc_xcp_t *x)
{
    return x->boot->run_bank == 0u ? 1u : 0u;
}

/* one bootloader command (MC_PROTO_CMD_FLASH_*) with request q[0 .. qn), as the bench protocol
 * runs it: its MC_PROTO_ERR_* code */
static uint32_t mc_xcp_pgm_run(mc_xcp_t *x, uint32_t cmd, const mc_proto_byte_t *q, uint32_t qn)
{
    mc_proto_byte_t p[MC_PROTO_FLASH_STATUS_RSP_SIZE + MC_PROTO_FLASH_BEGIN_RSP_SIZE];
    uint32_t err = MC_PROTO_ERR_OK;
    (void)mc_boot_command(x->boot, cmd, q, qn, p, (uint32_t)sizeof p, &err);
    if (x->pgm_log != 0) {
        x->pgm_log(x->pgm_ctx, cmd, err, q, p);
    }
    return err;
}

/* the bootloader's refusal as XCP's error (0: done) */
static uint32_t mc_xcp_pgm_code(uint32_t err)
{
    switch (err) {
    case MC_PROTO_ERR_OK: return 0;
    case MC_PROTO_ERR_NOT_READY: return MC_XCP_ERR_SEQUENCE;
    case MC_PROTO_ERR_VERIFY_FAILED: return MC_XCP_ERR_VERIFY;
    default: return MC_XCP_ERR_GENERIC; /* a flash fault, another target, a conflict */
    }
}

static uint32_t mc_xcp_pgm_boot(mc_xcp_t *x, uint32_t cmd, const mc_proto_byte_t *q, uint32_t qn)
{
    return mc_xcp_pgm_code(mc_xcp_pgm_run(x, cmd, q, qn));
}

/* the image header (hil/image.py: magic "HKIM", format 1, 64 bytes, its CRC-32 over bytes
 * 0 .. 59) as flash_begin, which erases the bank; 0 or XCP's error (nothing erased) */
static uint32_t mc_xcp_pgm_begin(mc_xcp_t *x)
{
    mc_proto_byte_t h[MC_XCP_PGM_HEADER], q[MC_PROTO_FLASH_BEGIN_REQ_SIZE];
    uint32_t i, e;
    for (i = 0; i < MC_XCP_PGM_HEADER; i++) {
        h[i] = (mc_proto_byte_t)x->pgm_hdr[i];
    }
    if (mc_proto_get_u32(h) != UINT32_C(0x4D494B48) || mc_proto_get_u16(h + 4) != 1u ||
        mc_proto_get_u16(h + 6) != MC_XCP_PGM_HEADER ||
        ~mc_proto_crc32_update(UINT32_C(0xFFFFFFFF), h, 60u) != mc_proto_get_u32(h + 60)) {
        return MC_XCP_ERR_GENERIC;
    }
    for (i = 0; i < MC_PROTO_FLASH_BEGIN_REQ_SIZE; i++) {
        q[i] = 0;
    }
    mc_proto_put_u8(q + MC_PROTO_FLASH_BEGIN_REQ_TARGET, mc_proto_get_u8(h + 8));
    mc_proto_put_u32(q + MC_PROTO_FLASH_BEGIN_REQ_VERSION, mc_proto_get_u32(h + 12));
    mc_proto_put_u32(q + MC_PROTO_FLASH_BEGIN_REQ_LENGTH, mc_proto_get_u32(h + 16));
    mc_proto_put_u32(q + MC_PROTO_FLASH_BEGIN_REQ_CRC32, mc_proto_get_u32(h + 20));
    e = mc_xcp_pgm_boot(x, MC_PROTO_CMD_FLASH_BEGIN, q, MC_PROTO_FLASH_BEGIN_REQ_SIZE);
    if (e == 0u) {
        x->pgm_length = mc_proto_get_u32(h + 16);
        x->pgm_crc32 = mc_proto_get_u32(h + 20);
        x->pgm_state = 3u;
    }
    return e;
}

/* flash_write of the gathered block, n bytes at payload offset off; again while its read-back
 * differs (the block is in RAM: a second program pulse clears the bits the first left set) */
static uint32_t mc_xcp_pgm_write(mc_xcp_t *x, uint32_t off, uint32_t n)
{
    mc_proto_byte_t q[MC_PROTO_FLASH_WRITE_REQ_SIZE + MC_BOOT_BLOCK];
    uint32_t i, err = MC_PROTO_ERR_BLOCK_CRC;
    mc_proto_put_u32(q + MC_PROTO_FLASH_WRITE_REQ_OFFSET, off);
    for (i = 0; i < n; i++) {
        q[MC_PROTO_FLASH_WRITE_REQ_DATA + i] = (mc_proto_byte_t)x->pgm_blk[i];
    }
    /* XCP carries no block CRC: the CRC-16 checks the read-back */
    mc_proto_put_u16(q + MC_PROTO_FLASH_WRITE_REQ_BLOCK_CRC16,
                     mc_proto_crc16(q + MC_PROTO_FLASH_WRITE_REQ_DATA, n, 0xFFFFu));
    for (i = 0; i <= MC_XCP_PGM_RETRIES && err == MC_PROTO_ERR_BLOCK_CRC; i++) {
        err = mc_xcp_pgm_run(x, MC_PROTO_CMD_FLASH_WRITE, q, MC_PROTO_FLASH_WRITE_REQ_SIZE + n);
    }
    return mc_xcp_pgm_code(err);
}

/* PROGRAM's bytes d[0 .. len) at the MTA: checked first (sequence, range), then the header's
 * (its last byte opens the bootloader's session), then the payload's into blocks; 0 or XCP's
 * error.  A refusal takes none of them: pgm_n, which says how much of the header and of the
 * block gathered holds, stays. */
static uint32_t mc_xcp_pgm_take(mc_xcp_t *x, const mc_proto_byte_t *d, uint32_t len)
{
    uint32_t at = x->mta - MC_XCP_PGM_SECTOR_START(x->pgm_sector); /* modular: below is huge */
    uint32_t end = x->pgm_state == 3u ? MC_XCP_PGM_HEADER + x->pgm_length : x->pgm_clear;
    uint32_t i, k, e, hn = 0;
    if (x->pgm_state < 2u) {
        return MC_XCP_ERR_SEQUENCE;
    }
    if (at >= x->pgm_clear || at > end || len > end - at) {
        return MC_XCP_ERR_OUT_OF_RANGE; /* outside what was cleared, or past the image's end */
    }
    if (at != x->pgm_n) {
        return MC_XCP_ERR_SEQUENCE; /* sequential programming only */
    }
    if (at < MC_XCP_PGM_HEADER) {
        hn = MC_XCP_PGM_HEADER - at < len ? MC_XCP_PGM_HEADER - at : len;
        for (i = 0; i < hn; i++) {
            x->pgm_hdr[at + i] = (unsigned char)(d[i] & 0xFFu);
        }
        if (at + hn == MC_XCP_PGM_HEADER) { /* the whole header: the image must fit the range */
            uint32_t length = ((uint32_t)x->pgm_hdr[16] | (uint32_t)x->pgm_hdr[17] << 8 |
                               (uint32_t)x->pgm_hdr[18] << 16 | (uint32_t)x->pgm_hdr[19] << 24);
            if (length > x->pgm_clear - MC_XCP_PGM_HEADER || len - hn > length) {
                return MC_XCP_ERR_OUT_OF_RANGE;
            }
            e = mc_xcp_pgm_begin(x);
            if (e != 0u) {
                return e;
            }
        }
    }
    for (i = hn; i < len; i++) {
        k = at + i - MC_XCP_PGM_HEADER; /* the payload's byte */
        x->pgm_blk[k % MC_BOOT_BLOCK] = (unsigned char)(d[i] & 0xFFu);
        if (k % MC_BOOT_BLOCK == MC_BOOT_BLOCK - 1u || k + 1u == x->pgm_length) {
            e = mc_xcp_pgm_write(x, k - k % MC_BOOT_BLOCK, k % MC_BOOT_BLOCK + 1u);
            if (e != 0u) {
                return e;
            }
        }
    }
    x->pgm_n = at + len;
    x->mta += len;
    return 0;
}

/* PROGRAM (next 0) or PROGRAM_NEXT (next 1): standard, or master block mode as for DOWNLOAD;
 * 0: no answer (a block continues) */
static uint32_t mc_xcp_pgm_program(mc_xcp_t *x, uint32_t next, const mc_proto_byte_t *cto, uint32_t n,
                                   mc_proto_byte_t *res)
{
    uint32_t cnt = cto[1] & 0xFFu, len = cnt < MC_XCP_MAX_CTO - 2u ? cnt : MC_XCP_MAX_CTO - 2u, e;
    if (n < 2u + len) {
        x->pgm_block_left = 0;
        return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
    }
    if (next) { /* an open block's next packet (any other command dropped the block) */
        if (cnt != x->pgm_block_left) {
            res[0] = MC_XCP_PID_ERR;
            res[1] = (mc_proto_byte_t)MC_XCP_ERR_SEQUENCE;
            res[2] = (mc_proto_byte_t)x->pgm_block_left; /* the count expected; the block dropped */
            x->pgm_block_left = 0;
            return 3u;
        }
    } else if (cnt == 0u) {
        return mc_xcp_ok(res); /* the end of a segment: every byte is programmed as it comes */
    } else if (cnt > MC_XCP_MAX_CTO - 2u) {
        if (cnt > MC_XCP_PGM_MAX_BS * (MC_XCP_MAX_CTO - 2u)) {
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
        }
        x->pgm_block_left = cnt; /* a block: its packets are answered at its end */
    }
    e = mc_xcp_pgm_take(x, cto + 2, len);
    if (e != 0u) {
        x->pgm_block_left = 0; /* a refused packet ends its block */
        return mc_xcp_err(res, e);
    }
    if (x->pgm_block_left > 0u) {
        x->pgm_block_left -= len;
        if (x->pgm_block_left > 0u) {
            return 0;
        }
    }
    return mc_xcp_ok(res);
}

/* GET_SECTOR_INFO mode 0 / 1 of sector cto[2] */
static uint32_t mc_xcp_pgm_sector(const mc_xcp_t *x, const mc_proto_byte_t *cto, mc_proto_byte_t *res)
{
    uint32_t mode = cto[1] & 0xFFu, k = cto[2] & 0xFFu, running = k != mc_xcp_pgm_stage(x);
    if (mode > 1u || k >= MC_XCP_PGM_SECTORS) {
        return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE); /* no sector names (mode 2) */
    }
    res[0] = MC_XCP_PID_RES;
    res[1] = (mc_proto_byte_t)(running ? MC_XCP_PGM_SEQ_NONE : 0u); /* clear first, */
    res[2] = (mc_proto_byte_t)(running ? MC_XCP_PGM_SEQ_NONE : 1u); /* then program */
    res[3] = 0;                                                     /* sequential programming */
    mc_proto_put_u32(res + 4, mode == 0u ? MC_XCP_PGM_SECTOR_START(k) : MC_XCP_PGM_SECTOR_BYTES);
    return 8u;
}

/* PROGRAM_VERIFY (mode 0: the slave's check; 1: the master's CRC-32 first) and PROGRAM_RESET
 * (the commit, then the reset): the bootloader's flash_verify and flash_commit */
static uint32_t mc_xcp_pgm_finish(mc_xcp_t *x, uint32_t cmd, const mc_proto_byte_t *cto, mc_proto_byte_t *res)
{
    mc_proto_byte_t q[MC_PROTO_FLASH_COMMIT_REQ_SIZE + MC_PROTO_FLASH_VERIFY_REQ_SIZE] = { 0 };
    uint32_t e;
    if (cmd == MC_XCP_CMD_PROGRAM_VERIFY) {
        if ((cto[1] & 0xFFu) > 1u) {
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
        }
        if (x->pgm_state != 3u) {
            return mc_xcp_err(res, MC_XCP_ERR_SEQUENCE);
        }
        if ((cto[1] & 0xFFu) == 1u && mc_proto_get_u32(cto + 4) != x->pgm_crc32) {
            return mc_xcp_err(res, MC_XCP_ERR_VERIFY);
        }
        e = mc_xcp_pgm_boot(x, MC_PROTO_CMD_FLASH_VERIFY, q, MC_PROTO_FLASH_VERIFY_REQ_SIZE);
        return e != 0u ? mc_xcp_err(res, e) : mc_xcp_ok(res);
    }
    if (x->busy != 0 && x->busy(x->pgm_ctx)) {
        return mc_xcp_err(res, MC_XCP_ERR_GENERIC); /* a reset must not drop a moving axis */
    }
    if (x->pgm_state == 3u) {
        mc_proto_put_u32(q + MC_PROTO_FLASH_COMMIT_REQ_CRC32, x->pgm_crc32);
        e = mc_xcp_pgm_boot(x, MC_PROTO_CMD_FLASH_COMMIT, q, MC_PROTO_FLASH_COMMIT_REQ_SIZE);
        if (e != 0u) {
            return mc_xcp_err(res, e);
        }
    }
    x->pgm_state = 0;
    x->pgm_reset = 1u;
    return mc_xcp_ok(res);
}

/* the PGM commands: their minimum lengths, ERR_CMD_UNKNOWN while PGM is not open; 0 for a
 * command that is not one */
static uint32_t mc_xcp_pgm_command(mc_xcp_t *x, uint32_t cmd, const mc_proto_byte_t *cto, uint32_t n,
                                   mc_proto_byte_t *res, uint32_t *len)
{
    uint32_t need, k, a;
    switch (cmd) {
    case MC_XCP_CMD_PROGRAM_START:
    case MC_XCP_CMD_PROGRAM_RESET:
    case MC_XCP_CMD_GET_PGM_PROCESSOR_INFO: need = 1u; break;
    case MC_XCP_CMD_PROGRAM:
    case MC_XCP_CMD_PROGRAM_NEXT: need = 2u; break;
    case MC_XCP_CMD_GET_SECTOR_INFO: need = 3u; break;
    case MC_XCP_CMD_PROGRAM_CLEAR:
    case MC_XCP_CMD_PROGRAM_VERIFY: need = 8u; break;
    default: return 0;
    }
    if (x->boot == 0) {
        *len = mc_xcp_err(res, MC_XCP_ERR_CMD_UNKNOWN);
    } else if (n < need) {
        *len = mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
    } else if (cmd == MC_XCP_CMD_PROGRAM_START) {
        if (x->busy != 0 && x->busy(x->pgm_ctx)) {
            *len = mc_xcp_err(res, MC_XCP_ERR_GENERIC); /* no flashing while a motion runs */
            return 1u;
        }
        x->pgm_state = 1u;
        res[0] = MC_XCP_PID_RES;
        res[1] = 0;
        res[2] = (mc_proto_byte_t)MC_XCP_MASTER_BLOCK_MODE; /* COMM_MODE_PGM */
        res[3] = (mc_proto_byte_t)MC_XCP_MAX_CTO;           /* MAX_CTO_PGM */
        res[4] = (mc_proto_byte_t)MC_XCP_PGM_MAX_BS;
        res[5] = 0; /* MIN_ST_PGM */
        res[6] = 0; /* QUEUE_SIZE_PGM */
        *len = 7u;
    } else if (cmd == MC_XCP_CMD_PROGRAM_CLEAR) {
        a = mc_proto_get_u32(cto + 4); /* the range */
        for (k = 0; k < MC_XCP_PGM_SECTORS && x->mta != MC_XCP_PGM_SECTOR_START(k); k++) {
        }
        if ((cto[1] & 0xFFu) != 0u || k == MC_XCP_PGM_SECTORS || a == 0u || a > MC_XCP_PGM_SECTOR_BYTES) {
            *len = mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE); /* absolute mode, one sector from its start */
        } else if (x->pgm_state == 0u) {
            *len = mc_xcp_err(res, MC_XCP_ERR_SEQUENCE);
        } else if (k != mc_xcp_pgm_stage(x)) {
            *len = mc_xcp_err(res, MC_XCP_ERR_ACCESS_DENIED); /* the running bank */
        } else {
            x->pgm_state = 2u;
            x->pgm_sector = k;
            x->pgm_clear = a;
            x->pgm_n = 0;
            *len = mc_xcp_ok(res);
        }
    } else if (cmd == MC_XCP_CMD_PROGRAM || cmd == MC_XCP_CMD_PROGRAM_NEXT) {
        *len = mc_xcp_pgm_program(x, cmd == MC_XCP_CMD_PROGRAM_NEXT, cto, n, res);
    } else if (cmd == MC_XCP_CMD_GET_PGM_PROCESSOR_INFO) {
        res[0] = MC_XCP_PID_RES;
        res[1] = 0x01u; /* PGM_PROPERTIES: absolute access mode; no compression, encryption, */
        res[2] = (mc_proto_byte_t)MC_XCP_PGM_SECTORS; /* non-sequential programming */
        *len = 3u;
    } else if (cmd == MC_XCP_CMD_GET_SECTOR_INFO) {
        *len = mc_xcp_pgm_sector(x, cto, res);
    } else if (x->pgm_state == 0u) {
        *len = mc_xcp_err(res, MC_XCP_ERR_SEQUENCE); /* PROGRAM_VERIFY, PROGRAM_RESET: no sequence */
    } else {
        *len = mc_xcp_pgm_finish(x, cmd, cto, res);
    }
    return 1u;
}

uint32_t mc_xcp_command(mc_xcp_t *x, const mc_proto_byte_t *cto, uint32_t n, mc_proto_byte_t *res)
{
    uint32_t cmd, len;
    if (n == 0u) {
        return 0;
    }
    x->rec_n = 0; /* a command without a CTR: the SxI record no longer the previous frame */
    cmd = cto[0] & 0xFFu;
    if (cmd != MC_XCP_CMD_DOWNLOAD && cmd != MC_XCP_CMD_DOWNLOAD_NEXT) {
        x->stage_n = x->block_left = 0; /* any other command drops an unfinished write */
    }
    if (cmd != MC_XCP_CMD_PROGRAM_NEXT) {
        x->pgm_block_left = 0; /* and an open PROGRAM block */
    }
    if (cmd == MC_XCP_CMD_CONNECT) {
        if (n < 2u) {
            return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
        }
        x->connected = 1u;
        x->done_n = 0; /* a new session: no DOWNLOAD of it to repeat */
        res[0] = MC_XCP_PID_RES;
        /* RESOURCE: CAL/PAG once a calibration range is open, DAQ once a transmitter is, PGM
         * once a bootloader is; no STIM */
        res[1] = (mc_proto_byte_t)((x->wr_size > 0u ? MC_XCP_RESOURCE_CAL_PAG : 0u) |
                                   (x->dto != 0 ? MC_XCP_RESOURCE_DAQ : 0u) |
                                   (x->boot != 0 ? MC_XCP_RESOURCE_PGM : 0u));
        /* COMM_MODE_BASIC: Intel byte order, byte granularity, no slave block mode; more in
         * GET_COMM_MODE_INFO (master block mode) */
        res[2] = (mc_proto_byte_t)MC_XCP_COMM_MODE_OPTIONAL;
        res[3] = MC_XCP_MAX_CTO;
        mc_proto_put_u16(res + 4, MC_XCP_MAX_DTO);
        res[6] = 1u;   /* protocol layer version 1.x */
        res[7] = 1u;   /* transport layer version 1.x */
        return 8u;
    }
    if (!x->connected) {
        return 0; /* a disconnected slave is silent (XCP part 2, CONNECT) */
    }
    if (mc_xcp_daq_command(x, cmd, cto, n, res, &len)) {
        return len;
    }
    if (mc_xcp_pgm_command(x, cmd, cto, n, res, &len)) {
        return len;
    }
    switch (cmd) {
    case MC_XCP_CMD_DISCONNECT:
        x->connected = 0;
        for (len = 0; len < x->n_lists; len++) { /* the session's measurement ends with it */
            x->list[len].running = x->list[len].selected = 0;
        }
        res[0] = MC_XCP_PID_RES;
        return 1u;
    case MC_XCP_CMD_GET_STATUS:
        res[0] = MC_XCP_PID_RES;
        res[1] = (mc_proto_byte_t)(mc_xcp_daq_running(x) ? MC_XCP_SESSION_DAQ_RUNNING : 0u); /* session status */
        res[2] = 0; /* resource protection: nothing locked */
        res[3] = 0;
        mc_proto_put_u16(res + 4, 0); /* session configuration id */
        return 6u;
    case MC_XCP_CMD_SYNCH:
        return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNCH);
    case MC_XCP_CMD_GET_COMM_MODE_INFO:
        res[0] = MC_XCP_PID_RES;
        res[1] = 0;
        res[2] = (mc_proto_byte_t)MC_XCP_MASTER_BLOCK_MODE; /* COMM_MODE_OPTIONAL: no interleaved mode */
        res[3] = 0;
        res[4] = (mc_proto_byte_t)MC_XCP_MAX_BS;
        res[5] = 0; /* MIN_ST: the slave takes packets back to back */
        res[6] = 0; /* QUEUE_SIZE */
        res[7] = 0x10u; /* XCP driver version 1.0 */
        return 8u;
    case MC_XCP_CMD_GET_ID:
        if (n < 2u) {
            return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
        }
        switch (cto[1] & 0xFFu) { /* the requested identification type: the string that answers it */
        case MC_XCP_ID_ASCII:
        case MC_XCP_ID_EPK: len = mc_xcp_id_mta(x, MC_XCP_IDS_EPK, 0xFFFFFFFFu); break;
        case MC_XCP_ID_A2L_NAME: len = mc_xcp_id_mta(x, MC_XCP_IDS_A2L_NAME, 0xFFFFFFFFu); break;
        default: len = 0; /* not held */
        }
        if (len == 0u) {
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
        }
        /* transfer mode 0: the master UPLOADs the string from the MTA */
        res[0] = MC_XCP_PID_RES;
        res[1] = 0; /* mode */
        res[2] = 0;
        res[3] = 0;
        mc_proto_put_u32(res + 4, len);
        return 8u;
    case MC_XCP_CMD_SET_MTA:
        if (n < 8u) {
            return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
        }
        if ((cto[3] & 0xFFu) != 0u) {
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE); /* one address space: extension 0 */
        }
        x->mta = mc_proto_get_u32(cto + 4);
        res[0] = MC_XCP_PID_RES;
        return 1u;
    case MC_XCP_CMD_UPLOAD:
        if (n < 2u) {
            return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
        }
        len = mc_xcp_read(x, x->mta, cto[1] & 0xFFu, res);
        if ((res[0] & 0xFFu) == MC_XCP_PID_RES) {
            x->mta += cto[1] & 0xFFu;
        }
        return len;
    case MC_XCP_CMD_SHORT_UPLOAD:
        if (n < 8u) {
            return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
        }
        if ((cto[3] & 0xFFu) != 0u) {
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
        }
        len = mc_xcp_read(x, mc_proto_get_u32(cto + 4), cto[1] & 0xFFu, res);
        if ((res[0] & 0xFFu) == MC_XCP_PID_RES) {
            x->mta = mc_proto_get_u32(cto + 4) + (cto[1] & 0xFFu);
        }
        return len;
    case MC_XCP_CMD_DOWNLOAD:
        return mc_xcp_download(x, 0, cto, n, res);
    case MC_XCP_CMD_DOWNLOAD_NEXT:
        return mc_xcp_download(x, 1u, cto, n, res);
    default:
        return mc_xcp_err(res, MC_XCP_ERR_CMD_UNKNOWN);
    }
}

uint32_t mc_xcp_command_ctr(mc_xcp_t *x, uint32_t ctr, const mc_proto_byte_t *cto, uint32_t n,
                            mc_proto_byte_t *res)
{
    uint32_t i, m;
    ctr &= 0xFFFFu;
    if (n > MC_XCP_MAX_CTO) {
        n = MC_XCP_MAX_CTO;
    }
    if (n > 0u && x->rec_n == n && x->rec_ctr == ctr && (cto[0] & 0xFFu) != MC_XCP_CMD_CONNECT) {
        for (i = 0; i < n && x->rec_cto[i] == (cto[i] & 0xFFu); i++) {
        }
        if (i == n) { /* the previous frame again: its answer again, nothing executed */
            for (i = 0; i < x->rec_res_n; i++) {
                res[i] = (mc_proto_byte_t)x->rec_res[i];
            }
            return x->rec_res_n;
        }
    }
    m = mc_xcp_command(x, cto, n, res);
    x->rec_ctr = ctr;
    x->rec_n = n;
    x->rec_res_n = m;
    for (i = 0; i < n; i++) {
        x->rec_cto[i] = (unsigned char)(cto[i] & 0xFFu);
    }
    for (i = 0; i < m; i++) {
        x->rec_res[i] = (unsigned char)(res[i] & 0xFFu);
    }
    return m;
}

/* --- XCP on SxI ------------------------------------------------------------------------------- */

/* the frame's bytes before its checksum: header, packet and the fill to a whole word */
static uint32_t mc_xcp_sxi_body(uint32_t n)
{
    return MC_XCP_SXI_HEADER + n + (n & 1u);
}

/* CHECKSUM_WORD: the sum of the little-endian words of d[0 .. n) (n even), mod 2**16 */
static uint32_t mc_xcp_sxi_sum(const mc_proto_byte_t *d, uint32_t n)
{
    uint32_t i, s = 0;
    for (i = 0; i + 1u < n; i += 2u) {
        s = (s + mc_proto_get_u16(d + i)) & 0xFFFFu;
    }
    return s;
}

uint32_t mc_xcp_sxi_frame(uint32_t ctr, const mc_proto_byte_t *pkt, uint32_t n, mc_proto_byte_t *out)
{
    uint32_t i, body;
    if (n == 0u || n > MC_XCP_MAX_CTO) {
        return 0;
    }
    mc_proto_put_u16(out, n);
    mc_proto_put_u16(out + 2, ctr & 0xFFFFu);
    for (i = 0; i < n; i++) {
        out[MC_XCP_SXI_HEADER + i] = (mc_proto_byte_t)(pkt[i] & 0xFFu);
    }
    body = mc_xcp_sxi_body(n);
    if ((n & 1u) != 0u) {
        out[MC_XCP_SXI_HEADER + n] = 0;
    }
    mc_proto_put_u16(out + body, mc_xcp_sxi_sum(out, body));
    return body + MC_XCP_SXI_CHECKSUM;
}

uint32_t mc_xcp_sxi_starts(uint32_t b0, uint32_t b1)
{
    b0 &= 0xFFu;
    return (b0 >= 1u && b0 <= MC_XCP_MAX_CTO && (b1 & 0xFFu) == 0u) ? 1u : 0u;
}

void mc_xcp_sxi_rx_reset(mc_xcp_sxi_rx_t *rx)
{
    rx->len = 0;
}

int32_t mc_xcp_sxi_rx_byte(mc_xcp_sxi_rx_t *rx, mc_proto_byte_t b, uint32_t *n, uint32_t *ctr)
{
    uint32_t len, body;
    rx->buf[rx->len++] = (mc_proto_byte_t)(b & 0xFFu);
    if (rx->len == 2u && !mc_xcp_sxi_starts(rx->buf[0], rx->buf[1])) {
        rx->len = 0; /* LEN out of range: no frame (and nothing to wait for) */
        return -1;
    }
    if (rx->len < MC_XCP_SXI_HEADER) {
        return 0;
    }
    len = mc_proto_get_u16(rx->buf); /* 1 .. MAX_CTO: the check above */
    body = mc_xcp_sxi_body(len);
    if (rx->len < body + MC_XCP_SXI_CHECKSUM) {
        return 0;
    }
    rx->len = 0;
    if (mc_xcp_sxi_sum(rx->buf, body) != mc_proto_get_u16(rx->buf + body)) {
        return -1;
    }
    *n = len;
    *ctr = mc_proto_get_u16(rx->buf + 2);
    return 1;
}
