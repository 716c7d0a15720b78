/*
 * mc_xcp.c -- the XCP slave's command processor (see mc_xcp.h).
 */
#include "mc_xcp.h"

void mc_xcp_init(mc_xcp_t *x, const void *mem, uint32_t size, uint32_t base)
{
    x->connected = 0;
    x->mta = base;
    x->base = base;
    x->size = size;
    x->mem = mem;
    x->wr_off = x->wr_size = 0;
    x->write = 0;
    x->ctx = 0;
    x->stage_addr = x->stage_n = 0;
    x->id = 0;
    x->id_size = x->id_addr = 0;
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
    x->stage_n = 0;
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
static uint32_t mc_xcp_read(const mc_xcp_t *x, uint32_t a, uint32_t n, mc_proto_byte_t *res)
{
    const unsigned char *m = (const unsigned char *)x->mem;
    uint32_t off = a - x->base, i; /* modular: an address below base is a huge offset */
    if (n == 0u || n > MC_XCP_MAX_CTO - 1u) {
        return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
    }
    if (off >= x->size || n > x->size - off) {
        if (!mc_xcp_in_id(x, a, n)) {
            return mc_xcp_err(res, MC_XCP_ERR_ACCESS_DENIED);
        }
        m = (const unsigned char *)x->id;
        off = a - x->id_addr;
    }
    res[0] = MC_XCP_PID_RES;
    for (i = 0; i < n; i++) {
        res[1u + i] = (mc_proto_byte_t)(m[off + i] & 0xFFu);
    }
    return 1u + n;
}

/* DOWNLOAD of cto[2 .. 2 + cto[1]) at the MTA (see mc_xcp.h: staged whole words) */
static uint32_t mc_xcp_download(mc_xcp_t *x, const mc_proto_byte_t *cto, uint32_t n, mc_proto_byte_t *res)
{
    uint32_t len, off, woff, start, have, i;
    if (n < 2u) {
        return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
    }
    len = cto[1] & 0xFFu;
    if (len == 0u || len > MC_XCP_MAX_CTO - 2u) { /* no block mode */
        return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
    }
    if (n < 2u + len) {
        return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
    }
    off = x->mta - x->base; /* modular, as in mc_xcp_read */
    if (off >= x->size || len > x->size - off) {
        /* the identification is readable, never writable */
        return mc_xcp_err(res, mc_xcp_in_id(x, x->mta, len) ? MC_XCP_ERR_WRITE_PROTECTED
                                                             : MC_XCP_ERR_ACCESS_DENIED);
    }
    woff = off - x->wr_off;
    if (x->wr_size == 0u || off < x->wr_off || woff >= x->wr_size || len > x->wr_size - woff) {
        return mc_xcp_err(res, MC_XCP_ERR_WRITE_PROTECTED);
    }
    /* a continuation of the stage, or a new write (which must start on a word) */
    have = (x->stage_n > 0u && x->mta == x->stage_addr + x->stage_n) ? x->stage_n : 0u;
    if (have == 0u && woff % MC_XCP_WORD != 0u) {
        return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
    }
    if (len > MC_XCP_STAGE_MAX - have) {
        return mc_xcp_err(res, MC_XCP_ERR_MEMORY_OVERFLOW);
    }
    start = have > 0u ? x->stage_addr : x->mta;
    /* bytes past stage_n count only once accepted: a refusal leaves the stage as it was */
    for (i = 0; i < len; i++) {
        x->stage[have + i] = (unsigned char)(cto[2u + i] & 0xFFu);
    }
    if ((have + len) % MC_XCP_WORD == 0u) {
        uint32_t e = x->write(x->ctx, start - x->base, x->stage, have + len);
        if (e != 0u) {
            return mc_xcp_err(res, e);
        }
        x->stage_n = 0;
    } else {
        x->stage_addr = start;
        x->stage_n = have + len;
    }
    x->mta += len;
    res[0] = MC_XCP_PID_RES;
    return 1u;
}

uint32_t mc_xcp_command(mc_xcp_t *x, const mc_proto_byte_t *cto, uint32_t n, mc_proto_byte_t *res)
{
    uint32_t cmd, len;
    if (n == 0u) {
        return 0;
    }
    cmd = cto[0] & 0xFFu;
    if (cmd != MC_XCP_CMD_DOWNLOAD) {
        x->stage_n = 0; /* any other command drops an unfinished write */
    }
    if (cmd == MC_XCP_CMD_CONNECT) {
        if (n < 2u) {
            return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
        }
        x->connected = 1u;
        res[0] = MC_XCP_PID_RES;
        /* RESOURCE: CAL/PAG once a calibration range is open; no DAQ, STIM, PGM yet */
        res[1] = x->wr_size > 0u ? MC_XCP_RESOURCE_CAL_PAG : 0u;
        res[2] = 0;    /* COMM_MODE_BASIC: Intel byte order, byte granularity, no block mode */
        res[3] = MC_XCP_MAX_CTO;
        mc_proto_put_u16(res + 4, MC_XCP_MAX_DTO);
        res[6] = 1u;   /* protocol layer version 1.x */
        res[7] = 1u;   /* transport layer version 1.x */
        return 8u;
    }
    if (!x->connected) {
        return 0; /* a disconnected slave is silent (XCP part 2, CONNECT) */
    }
    switch (cmd) {
    case MC_XCP_CMD_DISCONNECT:
        x->connected = 0;
        res[0] = MC_XCP_PID_RES;
        return 1u;
    case MC_XCP_CMD_GET_STATUS:
        res[0] = MC_XCP_PID_RES;
        res[1] = 0; /* session status */
        res[2] = 0; /* resource protection: nothing locked */
        res[3] = 0;
        mc_proto_put_u16(res + 4, 0); /* session configuration id */
        return 6u;
    case MC_XCP_CMD_SYNCH:
        return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNCH);
    case MC_XCP_CMD_GET_COMM_MODE_INFO:
        res[0] = MC_XCP_PID_RES;
        res[1] = 0;
        res[2] = 0; /* COMM_MODE_OPTIONAL: no master block mode, no interleaved mode */
        res[3] = 0;
        res[4] = 0; /* MAX_BS */
        res[5] = 0; /* MIN_ST */
        res[6] = 0; /* QUEUE_SIZE */
        res[7] = 0x10u; /* XCP driver version 1.0 */
        return 8u;
    case MC_XCP_CMD_GET_ID:
        if (n < 2u) {
            return mc_xcp_err(res, MC_XCP_ERR_CMD_SYNTAX);
        }
        len = cto[1] & 0xFFu; /* the requested identification type */
        if (x->id_size == 0u || (len != MC_XCP_ID_ASCII && len != MC_XCP_ID_EPK)) {
            return mc_xcp_err(res, MC_XCP_ERR_OUT_OF_RANGE);
        }
        x->mta = x->id_addr; /* transfer mode 0: the master UPLOADs the string from the MTA */
        res[0] = MC_XCP_PID_RES;
        res[1] = 0; /* mode */
        res[2] = 0;
        res[3] = 0;
        mc_proto_put_u32(res + 4, x->id_size);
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
        return mc_xcp_download(x, cto, n, res);
    default:
        return mc_xcp_err(res, MC_XCP_ERR_CMD_UNKNOWN);
    }
}
