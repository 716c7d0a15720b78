/*
 * mc_fw.c -- the bench firmware of MC_AXES axes (see mc_fw.h).  Packet layouts, codes and
 * offsets come from the generated mc_proto_defs.h (hil/protocol.toml); nothing here
 * restates them.
 */
#include "mc_fw.h"

#include <stddef.h>
#include <string.h>

#include "mc_dsp_util.h"
#include "mc_fw_hal.h"
#include "mc_params.h"

/* The build's identification (mc_fw.h), the XCP slave's strings (mc_xcp.h): the EPK and the A2L's
 * name -- the version of mc_fw.h and the build hash of the generated mc_params.h, both from their
 * macros -- and the event names. */
const char mc_fw_epk[] = "hilkit mc_fw " MC_FW_VERSION_STRING " build " MC_PARAMS_BUILD_HASH32_HEX "\0"
                         "mc_fw_" MC_FW_VERSION_STRING "_" MC_PARAMS_BUILD_HASH32_HEX "\0" MC_XCP_EVENT_NAMES;

/* --- tables from the generated lists ------------------------------------------------ */

/* every axis's power-on table (mc_axes.h), of this build: the axes header and mc_params.h must
 * come from one build (formats, tables, rates, FPGA codes), the runtime codes are per axis */
#if MC_AXES < 1 || MC_AXES > 6
#error "MC_AXES (mc_axes.h) must be 1 .. 6"
#endif
#if MC_AXES_BUILD_HASH32 != MC_PARAMS_BUILD_HASH32
#error "mc_axes.h is of another build than mc_params.h: generate both from one spec (hilkit gen)"
#endif
static const int64_t mc_fw_param_default[MC_AXES][MC_PROTO_N_PARAMS] = MC_AXES_PARAMS;

/* the formats are compound literals (not constant initialisers): a switch instead of a table */
#define MC_FW_PARAM_FMT(k, NAME) case k: return MC_##NAME##_FMT;
static mc_fix_fmt_t mc_fw_param_fmt(uint32_t k)
{
    switch (k) {
    MC_PROTO_PARAMS(MC_FW_PARAM_FMT)
    default: return mc_fix_fmt(0, 0, 0);
    }
}
#undef MC_FW_PARAM_FMT

/* MC_FW_P_<NAME>: the parameter-table index of coefficient NAME */
#define MC_FW_PARAM_INDEX(k, NAME) MC_FW_P_##NAME = k,
enum { MC_PROTO_PARAMS(MC_FW_PARAM_INDEX) MC_FW_P_END };
#undef MC_FW_PARAM_INDEX

#define MC_FW_CH_SHIFT(id, NAME, shift) shift,
static const uint32_t mc_fw_ch_shift[MC_PROTO_N_CHANNELS] = { MC_PROTO_CHANNELS(MC_FW_CH_SHIFT) };
#undef MC_FW_CH_SHIFT

/* --- log ------------------------------------------------------------------------------ */

static void mc_fw_log(mc_fw_t *fw, uint32_t event, uint32_t arg16, int32_t arg)
{
    mc_fw_log_t *e = &fw->log[fw->log_next % MC_FW_LOG_LEN];
    e->t_us = (uint32_t)(mc_fw_hal_time_us(fw->hal) & 0xFFFFFFFFu);
    e->event = event;
    e->arg16 = arg16 & 0xFFFFu;
    e->arg = arg;
    fw->log_next++;
}

static int32_t mc_fw_u32_to_i32(uint32_t u)
{
    return u <= (uint32_t)INT32_MAX ? (int32_t)u : -(int32_t)(~u) - 1;
}

/* --- init ----------------------------------------------------------------------------- */

static void mc_fw_xcp_open(mc_fw_t *fw, uint32_t base, uint32_t epk);

/* The running loops' coefficient set from the parameter table (every dsp coefficient; a
 * dsp name missing from the table fails to compile).  The table's FPGA codes are stored and
 * read back only: the FPGA current loop has its own (mc_params_pkg). */
static void mc_fw_apply_params(mc_fw_axis_t *ax)
{
#define MC_FW_COEF_FROM_PARAM(NAME, field) ax->coefs.field = ax->param[MC_FW_P_##NAME];
    MC_DSP_COEFS(MC_FW_COEF_FROM_PARAM)
#undef MC_FW_COEF_FROM_PARAM
}

static void mc_fw_loops_reset(mc_fw_axis_t *ax)
{
    mc_pos_pi_reset(&ax->pos);
    mc_rcsmc_reset(&ax->rcsmc);
    mc_csmc_reset(&ax->csmc);
    mc_vel_pi_reset(&ax->vel_pi);
    mc_eso_reset(&ax->eso);
    ax->pos_div = 0;
    ax->iq_ref = 0;
    ax->sat = 0;
}

/* 1 while a motion runs on any axis (a reset must not drop a moving axis) */
static int32_t mc_fw_any_motion(const mc_fw_t *fw)
{
    uint32_t a;
    for (a = 0; a < MC_AXES; a++) {
        if (fw->axis[a].motion != 0u) {
            return 1;
        }
    }
    return 0;
}

void mc_fw_init(mc_fw_t *fw, void *hal, uint32_t node, uint32_t sample_hz)
{
    uint32_t k, a;
    fw->hal = hal;
    fw->node = node & 0xFFu;
    fw->sample_hz = sample_hz;
    mc_proto_cobs_rx_reset(&fw->cobs);
    mc_proto_can_rx_reset(&fw->can);
    mc_xcp_sxi_rx_reset(&fw->sxi);
    fw->uart_t_us = 0;
    fw->sxi_tx_ctr = 0;
    fw->xcp_link = MC_FW_LINK_CAN;
    fw->rx_packets = fw->rx_crc_errors = fw->rx_framing_errors = fw->tx_packets = 0;
    fw->last_valid = fw->last_seq = fw->last_crc = fw->last_len = 0;
    fw->last_t_us = 0;
    fw->reset_requested = 0;
    for (a = 0; a < MC_AXES; a++) {
        mc_fw_axis_t *ax = &fw->axis[a];
        for (k = 0; k < MC_PROTO_N_PARAMS; k++) {
            ax->param[k] = mc_fw_param_default[a][k];
        }
        mc_fw_apply_params(ax);
        ax->motion = 0;
        ax->controller = 0;
        ax->theta_ref = ax->omega_ref = ax->theta = ax->omega = 0;
        mc_fw_loops_reset(ax);
    }
    fw->cap_state = 0;
    fw->cap_n_ch = 0;
    for (k = 0; k < MC_FW_CAP_CHANNELS; k++) {
        fw->cap_ch[k] = 0;
    }
    fw->cap_trig_ch = fw->cap_edge = fw->cap_dec_count = 0;
    fw->cap_decimation = 1;
    fw->cap_pre = fw->cap_len = fw->cap_wr = fw->cap_filled = fw->cap_post_left = 0;
    fw->cap_start = fw->cap_crc32 = 0;
    fw->cap_prev_valid = 0;
    fw->cap_level = fw->cap_prev = 0;
    fw->cap_trig_t_us = 0;
    fw->log_next = 0;
    fw->boot = 0;
    mc_fw_xcp_open(fw, 0, (uint32_t)sizeof *fw); /* offsets into *fw, the EPK just past it */
    mc_fw_log(fw, MC_PROTO_EV_BOOT, (MC_FW_VERSION_MAJOR << 8) | MC_FW_VERSION_MINOR,
              mc_fw_u32_to_i32(MC_PARAMS_SPEC_HASH32));
}

/* The event log of one bootloader command, from either protocol (the bench one's flash_* and
 * XCP's PGM, mc_xcp.h): its flash errors, a session opened, a commit */
static void mc_fw_log_flash(mc_fw_t *fw, uint32_t cmd, uint32_t err, const mc_proto_byte_t *q,
                            const mc_proto_byte_t *p)
{
    if (err == MC_PROTO_ERR_BLOCK_CRC || err == MC_PROTO_ERR_FLASH_FAILED || err == MC_PROTO_ERR_CONFLICT ||
        err == MC_PROTO_ERR_VERIFY_FAILED) {
        mc_fw_log(fw, MC_PROTO_EV_FLASH_ERROR, err,
                  cmd == MC_PROTO_CMD_FLASH_WRITE ? mc_fw_u32_to_i32(mc_proto_get_u32(q)) : -1);
    } else if (err == MC_PROTO_ERR_OK && cmd == MC_PROTO_CMD_FLASH_BEGIN) {
        mc_fw_log(fw, MC_PROTO_EV_FLASH_BEGIN, fw->boot->stage, mc_fw_u32_to_i32(fw->boot->length));
    } else if (err == MC_PROTO_ERR_OK && cmd == MC_PROTO_CMD_FLASH_COMMIT) {
        mc_fw_log(fw, MC_PROTO_EV_FLASH_COMMIT, fw->boot->stage,
                  mc_fw_u32_to_i32(mc_proto_get_u32(p + MC_PROTO_FLASH_COMMIT_RSP_SEQ)));
    }
}

static void mc_fw_xcp_flash_log(void *ctx, uint32_t cmd, uint32_t err, const mc_proto_byte_t *q,
                                const mc_proto_byte_t *p)
{
    mc_fw_log_flash((mc_fw_t *)ctx, cmd, err, q, p);
}

/* The XCP slave's PGM busy test (mc_xcp.h): no flashing, no reset while a motion runs */
static uint32_t mc_fw_xcp_busy(void *ctx)
{
    return mc_fw_any_motion((const mc_fw_t *)ctx) ? 1u : 0u;
}

void mc_fw_attach_boot(mc_fw_t *fw, mc_boot_t *boot)
{
    fw->boot = boot;
    mc_xcp_pgm(&fw->xcp, boot, mc_fw_xcp_busy, mc_fw_xcp_flash_log, fw); /* XCP PGM: this bootloader's commands */
    mc_fw_log(fw, MC_PROTO_EV_BOOT_IMAGE, boot->run_bank, mc_fw_u32_to_i32(mc_boot_running(boot)->version));
}

/* --- transmit --------------------------------------------------------------------------- */

static void mc_fw_send(mc_fw_t *fw, uint32_t link, const mc_proto_byte_t *pkt, uint32_t n)
{
    if (link == MC_FW_LINK_UART) {
        uint32_t m = mc_proto_cobs_encode(pkt, n, fw->frame, (uint32_t)sizeof fw->frame);
        if (m > 0u) {
            (void)mc_fw_hal_uart_tx(fw->hal, fw->frame, m);
        }
    } else {
        mc_proto_byte_t f[8];
        uint32_t k, dlc;
        for (k = 0; (dlc = mc_proto_can_segment(pkt, n, k, f)) > 0u; k++) {
            (void)mc_fw_hal_can_tx(fw->hal, MC_PROTO_CAN_RESPONSE_BASE + fw->node, f, dlc);
        }
    }
    fw->tx_packets++;
}

/* --- command handlers: each fills the payload at p and returns its length, or sets *err ---
 *
 * Contract of every handler (and of mc_boot_command): validate every field first, apply after.
 * A request answered with any error status leaves the board as it was -- parameters,
 * coefficients, motion and references, loop state, capture configuration, state and ring,
 * flash and boot session; only event records move (the log, link counters, the reply cache,
 * the bootloader's error count).  A half-applied refusal is worse than either outcome: the
 * host is told nothing happened, and data that still passes its CRC means something else.
 * The one exception is a fault of the flash itself (flash_failed, or a block whose read-back
 * differs), which may leave the staging bank partly programmed: never the running bank. */

#define MC_FW_RSP_ROOM (MC_PROTO_MAX_PACKET - MC_PROTO_RSP_HEADER - MC_PROTO_CRC_SIZE)

static uint32_t mc_fw_cmd_identify(mc_fw_t *fw, mc_proto_byte_t *p)
{
    mc_proto_put_u8(p + MC_PROTO_IDENTIFY_RSP_PROTO_VERSION, MC_PROTO_VERSION);
    mc_proto_put_u8(p + MC_PROTO_IDENTIFY_RSP_FW_MAJOR, MC_FW_VERSION_MAJOR);
    mc_proto_put_u8(p + MC_PROTO_IDENTIFY_RSP_FW_MINOR, MC_FW_VERSION_MINOR);
    mc_proto_put_u8(p + MC_PROTO_IDENTIFY_RSP_FW_PATCH, MC_FW_VERSION_PATCH);
    mc_proto_put_u32(p + MC_PROTO_IDENTIFY_RSP_SPEC_HASH32, MC_PARAMS_SPEC_HASH32);
    mc_proto_put_u32(p + MC_PROTO_IDENTIFY_RSP_BUILD_HASH32, MC_PARAMS_BUILD_HASH32);
    mc_proto_put_u16(p + MC_PROTO_IDENTIFY_RSP_N_PARAMS, MC_PROTO_N_PARAMS);
    mc_proto_put_u16(p + MC_PROTO_IDENTIFY_RSP_N_CHANNELS, MC_PROTO_N_CHANNELS);
    mc_proto_put_u32(p + MC_PROTO_IDENTIFY_RSP_RING_WORDS, MC_FW_RING_WORDS);
    mc_proto_put_u32(p + MC_PROTO_IDENTIFY_RSP_SAMPLE_HZ, fw->sample_hz);
    mc_proto_put_u16(p + MC_PROTO_IDENTIFY_RSP_MAX_PACKET, MC_PROTO_MAX_PACKET);
    mc_proto_put_u8(p + MC_PROTO_IDENTIFY_RSP_NODE, fw->node);
    mc_proto_put_u8(p + MC_PROTO_IDENTIFY_RSP_N_AXES, MC_AXES);
    {
        const mc_boot_image_t *img = fw->boot ? mc_boot_running(fw->boot) : 0;
        mc_proto_put_u32(p + MC_PROTO_IDENTIFY_RSP_IMAGE_VERSION, img ? img->version : 0u);
        mc_proto_put_u32(p + MC_PROTO_IDENTIFY_RSP_IMAGE_CRC32, img ? img->crc32 : 0u);
        mc_proto_put_u32(p + MC_PROTO_IDENTIFY_RSP_IMAGE_LENGTH, img ? img->length : 0u);
        mc_proto_put_u8(p + MC_PROTO_IDENTIFY_RSP_IMAGE_BANK, fw->boot ? fw->boot->run_bank : MC_BOOT_NO_BANK);
        mc_proto_put_u8(p + MC_PROTO_IDENTIFY_RSP_IMAGE_TARGET, fw->boot ? fw->boot->target : 0u);
        mc_proto_put_u16(p + MC_PROTO_IDENTIFY_RSP_IMAGE_TARGET + 1u, 0);
    }
    return MC_PROTO_IDENTIFY_RSP_SIZE;
}

/* The axis field of a request (every command that acts on one axis): outside the build it
 * is bad_argument, checked before anything else of the request is applied. */
static const mc_fw_axis_t *mc_fw_req_axis(const mc_fw_t *fw, const mc_proto_byte_t *field, uint32_t *err)
{
    uint32_t a = mc_proto_get_u8(field);
    if (a >= MC_AXES) {
        *err = MC_PROTO_ERR_BAD_ARGUMENT;
        return 0;
    }
    return &fw->axis[a];
}

static uint32_t mc_fw_cmd_status(mc_fw_t *fw, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p,
                                 uint32_t *err)
{
    uint64_t t = mc_fw_hal_time_us(fw->hal);
    const mc_fw_axis_t *ax;
    if (qn != MC_PROTO_STATUS_REQ_SIZE) {
        *err = MC_PROTO_ERR_BAD_LENGTH;
        return 0;
    }
    ax = mc_fw_req_axis(fw, q + MC_PROTO_STATUS_REQ_AXIS, err);
    if (ax == 0) {
        return 0;
    }
    mc_proto_put_u32(p + MC_PROTO_STATUS_RSP_T_US_LO, (uint32_t)(t & 0xFFFFFFFFu));
    mc_proto_put_u32(p + MC_PROTO_STATUS_RSP_T_US_HI, (uint32_t)(t >> 32));
    mc_proto_put_u8(p + MC_PROTO_STATUS_RSP_MOTION, ax->motion);
    mc_proto_put_u8(p + MC_PROTO_STATUS_RSP_CONTROLLER, ax->controller);
    mc_proto_put_u8(p + MC_PROTO_STATUS_RSP_CAPTURE_STATE, fw->cap_state);
    mc_proto_put_u8(p + MC_PROTO_STATUS_RSP_CAPTURE_STATE + 1u, 0);
    mc_proto_put_u32(p + MC_PROTO_STATUS_RSP_RX_PACKETS, fw->rx_packets);
    mc_proto_put_u32(p + MC_PROTO_STATUS_RSP_RX_CRC_ERRORS, fw->rx_crc_errors);
    mc_proto_put_u32(p + MC_PROTO_STATUS_RSP_RX_FRAMING_ERRORS, fw->rx_framing_errors);
    mc_proto_put_u32(p + MC_PROTO_STATUS_RSP_TX_PACKETS, fw->tx_packets);
    mc_proto_put_u32(p + MC_PROTO_STATUS_RSP_LOG_NEXT, fw->log_next);
    mc_proto_put_i64(p + MC_PROTO_STATUS_RSP_THETA, ax->theta);
    mc_proto_put_i64(p + MC_PROTO_STATUS_RSP_OMEGA, ax->omega);
    mc_proto_put_i64(p + MC_PROTO_STATUS_RSP_IQ_REF, ax->iq_ref);
    return MC_PROTO_STATUS_RSP_SIZE;
}

static uint32_t mc_fw_cmd_param_read(mc_fw_t *fw, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p,
                                     uint32_t *err)
{
    uint32_t first, count, k;
    const mc_fw_axis_t *ax;
    if (qn != MC_PROTO_PARAM_READ_REQ_SIZE) {
        *err = MC_PROTO_ERR_BAD_LENGTH;
        return 0;
    }
    ax = mc_fw_req_axis(fw, q + MC_PROTO_PARAM_READ_REQ_AXIS, err);
    if (ax == 0) {
        return 0;
    }
    first = mc_proto_get_u16(q + MC_PROTO_PARAM_READ_REQ_FIRST);
    count = mc_proto_get_u16(q + MC_PROTO_PARAM_READ_REQ_COUNT);
    if (first > MC_PROTO_N_PARAMS || count > MC_PROTO_N_PARAMS - first ||
        MC_PROTO_PARAM_READ_RSP_SIZE + count * 8u > MC_FW_RSP_ROOM) {
        *err = MC_PROTO_ERR_BAD_ARGUMENT;
        return 0;
    }
    mc_proto_put_u32(p + MC_PROTO_PARAM_READ_RSP_BUILD_HASH32, MC_PARAMS_BUILD_HASH32);
    mc_proto_put_u8(p + MC_PROTO_PARAM_READ_RSP_AXIS, mc_proto_get_u8(q + MC_PROTO_PARAM_READ_REQ_AXIS));
    mc_proto_put_u8(p + MC_PROTO_PARAM_READ_RSP_AXIS + 1u, 0);
    mc_proto_put_u16(p + MC_PROTO_PARAM_READ_RSP_FIRST, first);
    mc_proto_put_u16(p + MC_PROTO_PARAM_READ_RSP_COUNT, count);
    for (k = 0; k < count; k++) {
        mc_proto_put_i64(p + MC_PROTO_PARAM_READ_RSP_CODES + 8u * k, ax->param[first + k]);
    }
    return MC_PROTO_PARAM_READ_RSP_SIZE + 8u * count;
}

/* The one check-and-apply of a parameter write, for both ways in (the param_write command
 * and XCP DOWNLOAD, mc_fw_xcp_write): table range, no motion of the axis running, every code
 * inside its format; then all codes stored and applied to the axis's coefs, or none.  hash: the
 * build hash the request carried, checked by the caller and only logged here. */
static int32_t mc_fw_param_apply(mc_fw_t *fw, mc_fw_axis_t *ax, uint32_t hash, uint32_t first, uint32_t count,
                                 const int64_t *codes)
{
    uint32_t k;
    if (first > MC_PROTO_N_PARAMS || count > MC_PROTO_N_PARAMS - first) {
        return (int32_t)MC_PROTO_ERR_BAD_ARGUMENT;
    }
    if (ax->motion != 0u) {
        mc_fw_log(fw, MC_PROTO_EV_PARAM_REFUSED, MC_PROTO_ERR_BUSY, mc_fw_u32_to_i32(hash));
        return (int32_t)MC_PROTO_ERR_BUSY;
    }
    for (k = 0; k < count; k++) { /* all or nothing: check every code first */
        mc_fix_fmt_t f = mc_fw_param_fmt(first + k);
        if (codes[k] < mc_fix_min_code(f) || codes[k] > mc_fix_max_code(f)) {
            mc_fw_log(fw, MC_PROTO_EV_PARAM_REFUSED, MC_PROTO_ERR_RANGE, (int32_t)(first + k));
            return (int32_t)MC_PROTO_ERR_RANGE;
        }
    }
    for (k = 0; k < count; k++) {
        ax->param[first + k] = codes[k];
    }
    /* Applied at once: no running motion reads the set (a write during one is refused
     * above, and motion_start runs in this same context), so a control step that
     * preempts these stores sees motion 0 and uses none of it. */
    mc_fw_apply_params(ax);
    mc_fw_log(fw, MC_PROTO_EV_PARAM_WRITE, count, (int32_t)first);
    return 0;
}

int32_t mc_fw_param_write(mc_fw_t *fw, uint32_t axis, uint32_t hash, uint32_t first, uint32_t count,
                          const int64_t *codes)
{
    if (axis >= MC_AXES) {
        return (int32_t)MC_PROTO_ERR_BAD_ARGUMENT;
    }
    if (hash != MC_PARAMS_BUILD_HASH32) { /* another build: formats, tables, rates or FPGA codes */
        mc_fw_log(fw, MC_PROTO_EV_PARAM_REFUSED, MC_PROTO_ERR_HASH_MISMATCH, mc_fw_u32_to_i32(hash));
        return (int32_t)MC_PROTO_ERR_HASH_MISMATCH;
    }
    return mc_fw_param_apply(fw, &fw->axis[axis], hash, first, count, codes);
}

/* MC_FW_RUNTIME_<k>: 1 for the table entries the DSP runs with (every MC_DSP_COEFS name) */
#define MC_FW_RUNTIME_ENTRY(NAME, field) [MC_FW_P_##NAME] = 1u,
static const unsigned char mc_fw_param_runtime[MC_PROTO_N_PARAMS] = { MC_DSP_COEFS(MC_FW_RUNTIME_ENTRY) };
#undef MC_FW_RUNTIME_ENTRY

/* The XCP calibration range: from axis 0's param[] to the end of the last axis's (the axes'
 * other members between them are refused by mc_fw_xcp_write) */
#define MC_FW_XCP_CAL_OFF ((uint32_t)(offsetof(mc_fw_t, axis) + offsetof(mc_fw_axis_t, param)))
#define MC_FW_XCP_CAL_SIZE ((uint32_t)((MC_AXES - 1u) * sizeof(mc_fw_axis_t) + sizeof(((mc_fw_axis_t *)0)->param)))
/* every axis's param[] on the range's word grid (mc_xcp.h: words from the range's start) */
typedef char mc_fw_axis_whole_words[(sizeof(mc_fw_axis_t) % MC_XCP_WORD == 0u) ? 1 : -1];

/* The XCP slave's write callback (mc_xcp.h): whole staged int64 codes at byte offset off of
 * *fw, inside the calibration range: all of them inside one axis's param[] (the A2L's
 * NAME_axisK), else ERR_WRITE_PROTECTED.  The runtime DSP coefficients only -- the FPGA's
 * entries are fixed by the build (the A2L's READ_ONLY; their codes are in the build hash a bench
 * write carries): ERR_WRITE_PROTECTED.  Then the bench write's own check and apply
 * (mc_fw_param_apply: that axis not moving, every code in its format), without the build hash:
 * XCP's guard against an A2L of another build is the tool's EPK check (the A2L's EPK against
 * mc_fw_epk at its ADDR_EPK). */
static uint32_t mc_fw_xcp_write(void *ctx, uint32_t off, const unsigned char *bytes, uint32_t n)
{
    mc_fw_t *fw = (mc_fw_t *)ctx;
    int64_t codes[MC_PROTO_N_PARAMS];
    uint32_t rel = off - MC_FW_XCP_CAL_OFF; /* the range's bytes from axis 0's param[0] */
    uint32_t axis = rel / (uint32_t)sizeof(mc_fw_axis_t);
    uint32_t first = (rel % (uint32_t)sizeof(mc_fw_axis_t)) / (uint32_t)sizeof(int64_t);
    uint32_t count = n / (uint32_t)sizeof(int64_t), k;
    int32_t r;
    if (axis >= MC_AXES || first >= MC_PROTO_N_PARAMS || count > MC_PROTO_N_PARAMS - first) {
        return MC_XCP_ERR_WRITE_PROTECTED; /* between two axes' tables, or across one's end */
    }
    for (k = 0; k < count; k++) {
        if (!mc_fw_param_runtime[first + k]) {
            return MC_XCP_ERR_WRITE_PROTECTED;
        }
    }
    memcpy(codes, bytes, (size_t)count * sizeof(int64_t)); /* the object representation */
    r = mc_fw_param_apply(fw, &fw->axis[axis], MC_PARAMS_BUILD_HASH32, first, count, codes);
    if (r == (int32_t)MC_PROTO_ERR_BUSY) {
        return MC_XCP_ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE;
    }
    return r == 0 ? 0u : MC_XCP_ERR_OUT_OF_RANGE;
}

/* One XCP packet of the slave (a response or a DTO) on link: on CAN the slave's id, on RS485 an
 * SxI frame with the slave's next CTR.  1 when queued whole, 0 when the transmitter had no room
 * (nothing queued: never half a frame). */
static uint32_t mc_fw_xcp_send(mc_fw_t *fw, uint32_t link, const mc_proto_byte_t *pkt, uint32_t n)
{
    if (link == MC_FW_LINK_UART) {
        mc_proto_byte_t f[MC_XCP_SXI_MAX];
        uint32_t m = mc_xcp_sxi_frame(fw->sxi_tx_ctr, pkt, n, f);
        if (m == 0u || !mc_fw_hal_uart_tx(fw->hal, f, m)) {
            return 0;
        }
        fw->sxi_tx_ctr = (fw->sxi_tx_ctr + 1u) & 0xFFFFu;
        return 1u;
    }
    return mc_fw_hal_can_tx(fw->hal, MC_PROTO_XCP_CAN_ID_SLAVE_BASE + fw->node, pkt, n);
}

/* One XCP command packet from link (on RS485 with its SxI frame's CTR: a copy of the previous
 * frame is answered, not executed, mc_xcp.h): the slave's answer goes back on it, and the
 * session (its DTOs) is on it from now on. */
static void mc_fw_xcp_command(mc_fw_t *fw, uint32_t link, uint32_t ctr, const mc_proto_byte_t *cto, uint32_t n)
{
    mc_proto_byte_t res[MC_XCP_MAX_CTO];
    uint32_t k = n < MC_XCP_MAX_CTO ? n : MC_XCP_MAX_CTO;
    uint32_t m = link == MC_FW_LINK_UART ? mc_xcp_command_ctr(&fw->xcp, ctr, cto, k, res)
                                         : mc_xcp_command(&fw->xcp, cto, k, res);
    fw->xcp_link = link;
    if (m > 0u) {
        (void)mc_fw_xcp_send(fw, link, res, m);
    }
    if (mc_xcp_pgm_reset_due(&fw->xcp)) {
        mc_fw_hal_reset(fw->hal); /* PROGRAM_RESET, answered: the bootloader boots the new bank */
    }
}

/* The XCP slave's DTO transmitter and DAQ clock (mc_xcp.h): DTOs on the session's link, the
 * clock the board's time in us (its low 32 bits, the DTO timestamps). */
static uint32_t mc_fw_xcp_dto(void *ctx, const mc_proto_byte_t *dto, uint32_t n)
{
    mc_fw_t *fw = (mc_fw_t *)ctx;
    return mc_fw_xcp_send(fw, fw->xcp_link, dto, n);
}

static uint32_t mc_fw_xcp_clock(void *ctx)
{
    return (uint32_t)(mc_fw_hal_time_us(((mc_fw_t *)ctx)->hal) & 0xFFFFFFFFu);
}

static void mc_fw_xcp_open(mc_fw_t *fw, uint32_t base, uint32_t epk)
{
    mc_xcp_init(&fw->xcp, fw, (uint32_t)sizeof *fw, base);
    mc_xcp_calibration(&fw->xcp, MC_FW_XCP_CAL_OFF, MC_FW_XCP_CAL_SIZE, mc_fw_xcp_write, fw);
    mc_xcp_identification(&fw->xcp, mc_fw_epk, (uint32_t)sizeof mc_fw_epk, epk); /* every string with its NUL */
    mc_xcp_daq_io(&fw->xcp, mc_fw_xcp_dto, mc_fw_xcp_clock, fw);
    mc_xcp_daq_event_period(&fw->xcp, MC_XCP_EVENT_VELOCITY_LOOP, UINT64_C(1000000000), fw->sample_hz);
    if (fw->boot != 0) {
        mc_xcp_pgm(&fw->xcp, fw->boot, mc_fw_xcp_busy, mc_fw_xcp_flash_log, fw);
    }
}

static uint32_t mc_fw_cmd_param_write(mc_fw_t *fw, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p,
                                      uint32_t *err)
{
    uint32_t hash, first, count, k;
    int64_t codes[MC_PROTO_N_PARAMS];
    if (qn < MC_PROTO_PARAM_WRITE_REQ_SIZE) {
        *err = MC_PROTO_ERR_BAD_LENGTH;
        return 0;
    }
    hash = mc_proto_get_u32(q + MC_PROTO_PARAM_WRITE_REQ_BUILD_HASH32);
    first = mc_proto_get_u16(q + MC_PROTO_PARAM_WRITE_REQ_FIRST);
    count = mc_proto_get_u16(q + MC_PROTO_PARAM_WRITE_REQ_COUNT);
    if (qn != MC_PROTO_PARAM_WRITE_REQ_SIZE + 8u * count) {
        *err = MC_PROTO_ERR_BAD_LENGTH;
        return 0;
    }
    /* a count beyond the table is refused by mc_fw_param_write before it reads codes */
    for (k = 0; k < count && k < MC_PROTO_N_PARAMS; k++) {
        codes[k] = mc_proto_get_i64(q + MC_PROTO_PARAM_WRITE_REQ_CODES + 8u * k);
    }
    *err = (uint32_t)mc_fw_param_write(fw, mc_proto_get_u8(q + MC_PROTO_PARAM_WRITE_REQ_AXIS), hash, first, count,
                                       codes);
    if (*err != MC_PROTO_ERR_OK) {
        return 0;
    }
    mc_proto_put_u16(p + MC_PROTO_PARAM_WRITE_RSP_WRITTEN, count);
    return MC_PROTO_PARAM_WRITE_RSP_SIZE;
}

/* range checks shared by motion start and set-point streaming; omega is symmetric so that
 * the controllers' -omega_ref never overflows its format */
static int32_t mc_fw_position_ok(int64_t theta)
{
    return theta >= mc_fix_min_code(MC_FMT_POSITION) && theta <= mc_fix_max_code(MC_FMT_POSITION);
}

static int32_t mc_fw_omega_ok(int64_t omega)
{
    return omega >= -mc_fix_max_code(MC_FMT_OMEGA) && omega <= mc_fix_max_code(MC_FMT_OMEGA);
}

int32_t mc_fw_motion_start(mc_fw_t *fw, uint32_t axis, uint32_t mode, uint32_t controller, int64_t target)
{
    mc_fw_axis_t *ax;
    if (axis >= MC_AXES || mode > MC_FW_MODE_VELOCITY || controller > MC_FW_CTRL_PI ||
        !(mode == MC_FW_MODE_POSITION ? mc_fw_position_ok(target) : mc_fw_omega_ok(target))) {
        return (int32_t)MC_PROTO_ERR_BAD_ARGUMENT;
    }
    ax = &fw->axis[axis];
    mc_fw_loops_reset(ax);
    ax->controller = controller;
    if (mode == MC_FW_MODE_POSITION) {
        ax->theta_ref = target;
        ax->omega_ref = 0;
    } else {
        ax->theta_ref = ax->theta;
        ax->omega_ref = target;
    }
    ax->motion = mode + 1u;
    mc_fw_log(fw, MC_PROTO_EV_MOTION_START, axis << 8 | mode,
              (int32_t)(target > INT32_MAX ? INT32_MAX : (target < INT32_MIN ? INT32_MIN : target)));
    return 0;
}

int32_t mc_fw_motion_start_hold(mc_fw_t *fw, uint32_t axis, uint32_t mode, uint32_t controller, int64_t target,
                                int64_t iq_hold)
{
    const mc_fix_fmt_t iq_fmt = MC_FMT_IQ_REF;
    const mc_fix_fmt_t z2_fmt = MC_FMT_ESO_Z2;
    mc_fw_axis_t *ax;
    int32_t err;
    if (iq_hold < mc_fix_min_code(iq_fmt) || iq_hold > mc_fix_max_code(iq_fmt)) {
        return (int32_t)MC_PROTO_ERR_BAD_ARGUMENT;
    }
    err = mc_fw_motion_start(fw, axis, mode, controller, target);
    if (err != 0) {
        return err;
    }
    ax = &fw->axis[axis];
    if (controller == MC_FW_CTRL_RCSMC) { /* the disturbance iq_hold balances at rest: the ESO's equilibrium */
        int64_t z2 = mc_fix_mult(ax->coefs.eso_g_ts, MC_ESO_G_TS_FMT, iq_hold, iq_fmt, z2_fmt, MC_HALF_UP, MC_SAT);
        ax->eso.z2 = mc_fix_neg(z2, z2_fmt, z2_fmt, MC_FLOOR, MC_SAT);
    } else if (controller == MC_FW_CTRL_CSMC) {
        ax->csmc.s1 = mc_fix_resize(iq_hold, iq_fmt, MC_FMT_INTEGRATOR, MC_FLOOR, MC_SAT);
    } else {
        ax->vel_pi.s1 = mc_fix_resize(iq_hold, iq_fmt, MC_FMT_INTEGRATOR, MC_FLOOR, MC_SAT);
    }
    ax->iq_ref = iq_hold;
    return 0;
}

int32_t mc_fw_motion_stop(mc_fw_t *fw, uint32_t axis)
{
    if (axis >= MC_AXES) {
        return (int32_t)MC_PROTO_ERR_BAD_ARGUMENT;
    }
    fw->axis[axis].motion = 0;
    mc_fw_loops_reset(&fw->axis[axis]);
    mc_fw_log(fw, MC_PROTO_EV_MOTION_STOP, axis, 0);
    return 0;
}

int32_t mc_fw_set_reference(mc_fw_t *fw, uint32_t axis, int64_t theta_ref, int64_t omega_ref)
{
    mc_fw_axis_t *ax;
    if (axis >= MC_AXES) {
        return (int32_t)MC_PROTO_ERR_BAD_ARGUMENT;
    }
    ax = &fw->axis[axis];
    if (ax->motion == 0u) {
        return (int32_t)MC_PROTO_ERR_NOT_READY;
    }
    if (!mc_fw_position_ok(theta_ref) || !mc_fw_omega_ok(omega_ref)) {
        return (int32_t)MC_PROTO_ERR_RANGE;
    }
    if (ax->motion == MC_FW_MODE_POSITION + 1u) {
        ax->theta_ref = theta_ref; /* omega_ref stays the position PI's output */
    } else {
        ax->omega_ref = omega_ref;
    }
    return 0;
}

/* the block states are int64_t only (the models' word layout): a copy of the object
 * representation is the word list */
typedef char mc_fw_pos_words_check[sizeof(mc_pos_pi_t) == MC_FW_WORDS(mc_pos_pi_t) * sizeof(int64_t) ? 1 : -1];
typedef char mc_fw_rcsmc_words_check[sizeof(mc_rcsmc_t) == MC_FW_WORDS(mc_rcsmc_t) * sizeof(int64_t) ? 1 : -1];
typedef char mc_fw_csmc_words_check[sizeof(mc_csmc_t) == MC_FW_WORDS(mc_csmc_t) * sizeof(int64_t) ? 1 : -1];
typedef char mc_fw_vel_pi_words_check[sizeof(mc_vel_pi_t) == MC_FW_WORDS(mc_vel_pi_t) * sizeof(int64_t) ? 1 : -1];
typedef char mc_fw_eso_words_check[sizeof(mc_eso_t) == MC_FW_WORDS(mc_eso_t) * sizeof(int64_t) ? 1 : -1];

static int64_t *mc_fw_put_words(int64_t *w, const void *state, size_t size)
{
    memcpy(w, state, size);
    return w + size / sizeof(int64_t);
}

uint32_t mc_fw_loop_state(const mc_fw_t *fw, uint32_t axis, int64_t *words, uint32_t max_words)
{
    int64_t *w = words;
    const mc_fw_axis_t *ax;
    if (axis >= MC_AXES || max_words < MC_FW_LOOP_STATE_WORDS) {
        return 0;
    }
    ax = &fw->axis[axis];
    *w++ = ax->theta_ref;
    *w++ = ax->omega_ref;
    *w++ = ax->theta;
    *w++ = ax->omega;
    *w++ = ax->iq_ref;
    *w++ = ax->sat;
    *w++ = (int64_t)ax->pos_div;
    w = mc_fw_put_words(w, &ax->pos, sizeof ax->pos);
    w = mc_fw_put_words(w, &ax->rcsmc, sizeof ax->rcsmc);
    w = mc_fw_put_words(w, &ax->csmc, sizeof ax->csmc);
    w = mc_fw_put_words(w, &ax->vel_pi, sizeof ax->vel_pi);
    (void)mc_fw_put_words(w, &ax->eso, sizeof ax->eso);
    return MC_FW_LOOP_STATE_WORDS;
}

static uint32_t mc_fw_cmd_motion_start(mc_fw_t *fw, const mc_proto_byte_t *q, uint32_t qn, uint32_t *err)
{
    if (qn != MC_PROTO_MOTION_START_REQ_SIZE) {
        *err = MC_PROTO_ERR_BAD_LENGTH;
        return 0;
    }
    *err = (uint32_t)mc_fw_motion_start_hold(fw, mc_proto_get_u8(q + MC_PROTO_MOTION_START_REQ_AXIS),
                                             mc_proto_get_u8(q + MC_PROTO_MOTION_START_REQ_MODE),
                                             mc_proto_get_u8(q + MC_PROTO_MOTION_START_REQ_CONTROLLER),
                                             mc_proto_get_i64(q + MC_PROTO_MOTION_START_REQ_TARGET),
                                             mc_proto_get_i64(q + MC_PROTO_MOTION_START_REQ_HOLD));
    return 0;
}

static uint32_t mc_fw_cmd_motion_set(mc_fw_t *fw, const mc_proto_byte_t *q, uint32_t qn, uint32_t *err)
{
    if (qn != MC_PROTO_MOTION_SET_REQ_SIZE) {
        *err = MC_PROTO_ERR_BAD_LENGTH;
        return 0;
    }
    *err = (uint32_t)mc_fw_set_reference(fw, mc_proto_get_u8(q + MC_PROTO_MOTION_SET_REQ_AXIS),
                                         mc_proto_get_i64(q + MC_PROTO_MOTION_SET_REQ_THETA_REF),
                                         mc_proto_get_i64(q + MC_PROTO_MOTION_SET_REQ_OMEGA_REF));
    return 0;
}

/* every axis's motion started in the same period (their position loops then run in one
 * phase); every axis checked as mc_fw_motion_start_hold checks it before any starts */
static uint32_t mc_fw_cmd_motion_start_axes(mc_fw_t *fw, const mc_proto_byte_t *q, uint32_t qn, uint32_t *err)
{
    const mc_fix_fmt_t iq_fmt = MC_FMT_IQ_REF;
    uint32_t a, mode, controller;
    if (qn != MC_PROTO_MOTION_START_AXES_REQ_SIZE + 16u * MC_AXES) {
        *err = MC_PROTO_ERR_BAD_LENGTH;
        return 0;
    }
    mode = mc_proto_get_u8(q + MC_PROTO_MOTION_START_AXES_REQ_MODE);
    controller = mc_proto_get_u8(q + MC_PROTO_MOTION_START_AXES_REQ_CONTROLLER);
    for (a = 0; a < MC_AXES; a++) {
        int64_t target = mc_proto_get_i64(q + MC_PROTO_MOTION_START_AXES_REQ_REFS + 8u * a);
        int64_t hold = mc_proto_get_i64(q + MC_PROTO_MOTION_START_AXES_REQ_REFS + 8u * (MC_AXES + a));
        if (mode > MC_FW_MODE_VELOCITY || controller > MC_FW_CTRL_PI ||
            !(mode == MC_FW_MODE_POSITION ? mc_fw_position_ok(target) : mc_fw_omega_ok(target)) ||
            hold < mc_fix_min_code(iq_fmt) || hold > mc_fix_max_code(iq_fmt)) {
            *err = MC_PROTO_ERR_BAD_ARGUMENT;
            return 0;
        }
    }
    for (a = 0; a < MC_AXES; a++) {
        (void)mc_fw_motion_start_hold(fw, a, mode, controller,
                                      mc_proto_get_i64(q + MC_PROTO_MOTION_START_AXES_REQ_REFS + 8u * a),
                                      mc_proto_get_i64(q + MC_PROTO_MOTION_START_AXES_REQ_REFS + 8u * (MC_AXES + a)));
    }
    return 0;
}

/* every axis's set-point in the same period (one request: a coordinated move's axes do not
 * drift apart by the requests' spacing); every axis checked before any is changed */
static uint32_t mc_fw_cmd_motion_set_axes(mc_fw_t *fw, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p,
                                          uint32_t *err)
{
    uint64_t t = mc_fw_hal_time_us(fw->hal);
    uint32_t a;
    if (qn != MC_PROTO_MOTION_SET_AXES_REQ_SIZE + 8u * MC_AXES) {
        *err = MC_PROTO_ERR_BAD_LENGTH;
        return 0;
    }
    for (a = 0; a < MC_AXES; a++) {
        if (fw->axis[a].motion == 0u) {
            *err = MC_PROTO_ERR_NOT_READY;
            return 0;
        }
    }
    for (a = 0; a < MC_AXES; a++) {
        int64_t v = mc_proto_get_i64(q + MC_PROTO_MOTION_SET_AXES_REQ_REFS + 8u * a);
        if (!(fw->axis[a].motion == MC_FW_MODE_POSITION + 1u ? mc_fw_position_ok(v) : mc_fw_omega_ok(v))) {
            *err = MC_PROTO_ERR_RANGE;
            return 0;
        }
    }
    for (a = 0; a < MC_AXES; a++) {
        const mc_fw_axis_t *ax = &fw->axis[a];
        int64_t v = mc_proto_get_i64(q + MC_PROTO_MOTION_SET_AXES_REQ_REFS + 8u * a);
        int32_t pos = ax->motion == MC_FW_MODE_POSITION + 1u;
        (void)mc_fw_set_reference(fw, a, pos ? v : ax->theta_ref, pos ? ax->omega_ref : v);
    }
    mc_proto_put_u32(p + MC_PROTO_MOTION_SET_AXES_RSP_T_US_LO, (uint32_t)(t & 0xFFFFFFFFu));
    mc_proto_put_u32(p + MC_PROTO_MOTION_SET_AXES_RSP_T_US_HI, (uint32_t)(t >> 32));
    return MC_PROTO_MOTION_SET_AXES_RSP_SIZE;
}

static uint32_t mc_fw_cmd_capture_arm(mc_fw_t *fw, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p,
                                      uint32_t *err)
{
    uint32_t n_ch, trig, edge, dec, pre, len, k, ch[MC_FW_CAP_CHANNELS];
    if (qn < MC_PROTO_CAPTURE_ARM_REQ_SIZE) {
        *err = MC_PROTO_ERR_BAD_LENGTH;
        return 0;
    }
    n_ch = qn - MC_PROTO_CAPTURE_ARM_REQ_SIZE;
    trig = mc_proto_get_u8(q + MC_PROTO_CAPTURE_ARM_REQ_TRIG_CHANNEL);
    edge = mc_proto_get_u8(q + MC_PROTO_CAPTURE_ARM_REQ_EDGE);
    dec = mc_proto_get_u16(q + MC_PROTO_CAPTURE_ARM_REQ_DECIMATION);
    pre = mc_proto_get_u32(q + MC_PROTO_CAPTURE_ARM_REQ_PRE_TRIGGER);
    len = mc_proto_get_u32(q + MC_PROTO_CAPTURE_ARM_REQ_LENGTH);
    if (n_ch == 0u || n_ch > MC_FW_CAP_CHANNELS || trig >= MC_FW_CAP_CHANNELS || edge > 3u || dec == 0u ||
        len == 0u || len > MC_FW_RING_WORDS / n_ch || pre >= len) {
        *err = MC_PROTO_ERR_BAD_ARGUMENT;
        return 0;
    }
    /* the channel list into a local copy: a refused arm must not relabel the columns of a
     * done or running capture (its CRC-32 would still pass) */
    for (k = 0; k < n_ch; k++) {
        ch[k] = mc_proto_get_u8(q + MC_PROTO_CAPTURE_ARM_REQ_CHANNELS + k);
        if (ch[k] >= MC_FW_CAP_CHANNELS) {
            *err = MC_PROTO_ERR_BAD_ARGUMENT;
            return 0;
        }
    }
    /* every field checked: apply */
    for (k = 0; k < n_ch; k++) {
        fw->cap_ch[k] = ch[k];
    }
    fw->cap_n_ch = n_ch;
    fw->cap_trig_ch = trig;
    fw->cap_edge = edge;
    fw->cap_decimation = dec;
    fw->cap_dec_count = 0;
    fw->cap_pre = pre;
    fw->cap_len = len;
    fw->cap_wr = fw->cap_filled = fw->cap_post_left = fw->cap_start = fw->cap_crc32 = 0;
    fw->cap_prev_valid = 0;
    fw->cap_level = mc_proto_get_i64(q + MC_PROTO_CAPTURE_ARM_REQ_LEVEL);
    fw->cap_trig_t_us = 0;
    fw->cap_state = 1;
    mc_fw_log(fw, MC_PROTO_EV_CAPTURE_ARMED, n_ch, (int32_t)len);
    mc_proto_put_u32(p + MC_PROTO_CAPTURE_ARM_RSP_LENGTH, len);
    return MC_PROTO_CAPTURE_ARM_RSP_SIZE;
}

static uint32_t mc_fw_cmd_capture_status(mc_fw_t *fw, mc_proto_byte_t *p)
{
    uint32_t k;
    mc_proto_put_u8(p + MC_PROTO_CAPTURE_STATUS_RSP_STATE, fw->cap_state);
    mc_proto_put_u8(p + MC_PROTO_CAPTURE_STATUS_RSP_N_CHANNELS, fw->cap_n_ch);
    mc_proto_put_u16(p + MC_PROTO_CAPTURE_STATUS_RSP_DECIMATION, fw->cap_decimation);
    mc_proto_put_u32(p + MC_PROTO_CAPTURE_STATUS_RSP_LENGTH, fw->cap_len);
    mc_proto_put_u32(p + MC_PROTO_CAPTURE_STATUS_RSP_PRE_TRIGGER, fw->cap_pre);
    mc_proto_put_u32(p + MC_PROTO_CAPTURE_STATUS_RSP_TRIGGER_T_US_LO, (uint32_t)(fw->cap_trig_t_us & 0xFFFFFFFFu));
    mc_proto_put_u32(p + MC_PROTO_CAPTURE_STATUS_RSP_TRIGGER_T_US_HI, (uint32_t)(fw->cap_trig_t_us >> 32));
    mc_proto_put_u32(p + MC_PROTO_CAPTURE_STATUS_RSP_SAMPLE_HZ, fw->sample_hz);
    mc_proto_put_u32(p + MC_PROTO_CAPTURE_STATUS_RSP_N_BYTES, fw->cap_state == 3u ? fw->cap_len * fw->cap_n_ch * 4u : 0u);
    mc_proto_put_u32(p + MC_PROTO_CAPTURE_STATUS_RSP_CRC32, fw->cap_crc32);
    for (k = 0; k < fw->cap_n_ch; k++) {
        mc_proto_put_u8(p + MC_PROTO_CAPTURE_STATUS_RSP_CHANNELS + k, fw->cap_ch[k]);
    }
    return MC_PROTO_CAPTURE_STATUS_RSP_SIZE + fw->cap_n_ch;
}

/** Byte b of the capture in time order (samples oldest first, channels interleaved, i32 LE). */
static uint32_t mc_fw_cap_byte(const mc_fw_t *fw, uint32_t b)
{
    uint32_t word = b / 4u, sample = word / fw->cap_n_ch, ch = word % fw->cap_n_ch;
    uint32_t slot = (fw->cap_start + sample) % fw->cap_len;
    uint32_t v = (uint32_t)fw->ring[slot * fw->cap_n_ch + ch];
    return (v >> (8u * (b % 4u))) & 0xFFu;
}

static uint32_t mc_fw_cmd_capture_read(mc_fw_t *fw, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p,
                                       uint32_t *err)
{
    uint32_t off, max_len, total, n, k;
    if (qn != MC_PROTO_CAPTURE_READ_REQ_SIZE) {
        *err = MC_PROTO_ERR_BAD_LENGTH;
        return 0;
    }
    if (fw->cap_state != 3u) {
        *err = MC_PROTO_ERR_NOT_READY;
        return 0;
    }
    off = mc_proto_get_u32(q + MC_PROTO_CAPTURE_READ_REQ_OFFSET);
    max_len = mc_proto_get_u16(q + MC_PROTO_CAPTURE_READ_REQ_MAX_LEN);
    total = fw->cap_len * fw->cap_n_ch * 4u;
    if (off > total) {
        *err = MC_PROTO_ERR_BAD_ARGUMENT;
        return 0;
    }
    n = total - off;
    if (n > max_len) {
        n = max_len;
    }
    if (n > MC_FW_RSP_ROOM - MC_PROTO_CAPTURE_READ_RSP_SIZE) {
        n = MC_FW_RSP_ROOM - MC_PROTO_CAPTURE_READ_RSP_SIZE;
    }
    mc_proto_put_u32(p + MC_PROTO_CAPTURE_READ_RSP_OFFSET, off);
    mc_proto_put_u32(p + MC_PROTO_CAPTURE_READ_RSP_N_BYTES, total);
    for (k = 0; k < n; k++) {
        mc_proto_put_u8(p + MC_PROTO_CAPTURE_READ_RSP_DATA + k, mc_fw_cap_byte(fw, off + k));
    }
    return MC_PROTO_CAPTURE_READ_RSP_SIZE + n;
}

static uint32_t mc_fw_cmd_log_read(mc_fw_t *fw, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p,
                                   uint32_t *err)
{
    uint32_t first, s, n = 0;
    if (qn != MC_PROTO_LOG_READ_REQ_SIZE) {
        *err = MC_PROTO_ERR_BAD_LENGTH;
        return 0;
    }
    first = mc_proto_get_u32(q + MC_PROTO_LOG_READ_REQ_FIRST);
    if (fw->log_next > MC_FW_LOG_LEN && first < fw->log_next - MC_FW_LOG_LEN) {
        first = fw->log_next - MC_FW_LOG_LEN; /* older entries were overwritten */
    }
    if (first > fw->log_next) {
        first = fw->log_next;
    }
    for (s = first; s < fw->log_next; s++) {
        const mc_fw_log_t *e = &fw->log[s % MC_FW_LOG_LEN];
        mc_proto_byte_t *r = p + MC_PROTO_LOG_READ_RSP_ENTRIES + n * MC_PROTO_LOG_SIZE;
        if (MC_PROTO_LOG_READ_RSP_SIZE + (n + 1u) * MC_PROTO_LOG_SIZE > MC_FW_RSP_ROOM) {
            break;
        }
        mc_proto_put_u32(r + MC_PROTO_LOG_T_US, e->t_us);
        mc_proto_put_u16(r + MC_PROTO_LOG_EVENT, e->event);
        mc_proto_put_u16(r + MC_PROTO_LOG_ARG16, e->arg16);
        mc_proto_put_i32(r + MC_PROTO_LOG_ARG, e->arg);
        n++;
    }
    mc_proto_put_u32(p + MC_PROTO_LOG_READ_RSP_FIRST, first);
    mc_proto_put_u32(p + MC_PROTO_LOG_READ_RSP_NEXT, first + n);
    return MC_PROTO_LOG_READ_RSP_SIZE + n * MC_PROTO_LOG_SIZE;
}

/* --- dispatch --------------------------------------------------------------------------- */

void mc_fw_handle_packet(mc_fw_t *fw, uint32_t link, const mc_proto_byte_t *pkt, uint32_t n)
{
    uint32_t node, seq, cmd, qn, len = 0, err = MC_PROTO_ERR_OK, crc;
    uint64_t now;
    const mc_proto_byte_t *q;
    mc_proto_byte_t *p = fw->rsp + MC_PROTO_RSP_HEADER;
    int32_t chk = mc_proto_check(pkt, n);
    if (chk != 0) {
        if (chk == -2) {
            fw->rx_crc_errors++;
            mc_fw_log(fw, MC_PROTO_EV_CRC_ERROR, link, (int32_t)fw->rx_crc_errors);
        } else {
            fw->rx_framing_errors++;
            mc_fw_log(fw, MC_PROTO_EV_FRAMING_ERROR, link, (int32_t)fw->rx_framing_errors);
        }
        return;
    }
    node = mc_proto_get_u8(pkt);
    seq = mc_proto_get_u8(pkt + 1);
    cmd = mc_proto_get_u8(pkt + 2);
    if (node != fw->node || (cmd & 0x80u) != 0u) {
        return; /* another board's request, or a response: not ours to answer */
    }
    fw->rx_packets++;
    crc = mc_proto_get_u16(pkt + n - 2u);
    now = mc_fw_hal_time_us(fw->hal);
    if (fw->last_valid && seq == fw->last_seq && crc == fw->last_crc && now - fw->last_t_us <= MC_FW_REPLY_CACHE_US) {
        mc_fw_log(fw, MC_PROTO_EV_RETRY_ANSWERED, seq, (int32_t)cmd);
        mc_fw_send(fw, link, fw->rsp, fw->last_len);
        return;
    }
    q = pkt + MC_PROTO_REQ_HEADER;
    qn = n - MC_PROTO_REQ_HEADER - MC_PROTO_CRC_SIZE;
    switch (cmd) {
    case MC_PROTO_CMD_IDENTIFY:
        if (qn != MC_PROTO_IDENTIFY_REQ_SIZE) {
            err = MC_PROTO_ERR_BAD_LENGTH;
        } else {
            len = mc_fw_cmd_identify(fw, p);
        }
        break;
    case MC_PROTO_CMD_STATUS:
        len = mc_fw_cmd_status(fw, q, qn, p, &err);
        break;
    case MC_PROTO_CMD_RESET:
        if (qn != MC_PROTO_RESET_REQ_SIZE) {
            err = MC_PROTO_ERR_BAD_LENGTH;
        } else if (mc_proto_get_u32(q + MC_PROTO_RESET_REQ_KEY) != MC_PROTO_RESET_KEY) {
            err = MC_PROTO_ERR_BAD_ARGUMENT;
        } else if (mc_fw_any_motion(fw)) {
            err = MC_PROTO_ERR_BUSY; /* stop the drive first: a reset must not drop a moving axis */
        } else {
            fw->reset_requested = 1u;
        }
        break;
    case MC_PROTO_CMD_PARAM_READ:
        len = mc_fw_cmd_param_read(fw, q, qn, p, &err);
        break;
    case MC_PROTO_CMD_PARAM_WRITE:
        len = mc_fw_cmd_param_write(fw, q, qn, p, &err);
        break;
    case MC_PROTO_CMD_MOTION_START:
        len = mc_fw_cmd_motion_start(fw, q, qn, &err);
        break;
    case MC_PROTO_CMD_MOTION_STOP:
        if (qn != MC_PROTO_MOTION_STOP_REQ_SIZE) {
            err = MC_PROTO_ERR_BAD_LENGTH;
        } else {
            err = (uint32_t)mc_fw_motion_stop(fw, mc_proto_get_u8(q + MC_PROTO_MOTION_STOP_REQ_AXIS));
        }
        break;
    case MC_PROTO_CMD_MOTION_SET:
        len = mc_fw_cmd_motion_set(fw, q, qn, &err);
        break;
    case MC_PROTO_CMD_MOTION_START_AXES:
        len = mc_fw_cmd_motion_start_axes(fw, q, qn, &err);
        break;
    case MC_PROTO_CMD_MOTION_SET_AXES:
        len = mc_fw_cmd_motion_set_axes(fw, q, qn, p, &err);
        break;
    case MC_PROTO_CMD_CAPTURE_ARM:
        len = mc_fw_cmd_capture_arm(fw, q, qn, p, &err);
        break;
    case MC_PROTO_CMD_CAPTURE_STATUS:
        if (qn != MC_PROTO_CAPTURE_STATUS_REQ_SIZE) {
            err = MC_PROTO_ERR_BAD_LENGTH;
        } else {
            len = mc_fw_cmd_capture_status(fw, p);
        }
        break;
    case MC_PROTO_CMD_CAPTURE_READ:
        len = mc_fw_cmd_capture_read(fw, q, qn, p, &err);
        break;
    case MC_PROTO_CMD_LOG_READ:
        len = mc_fw_cmd_log_read(fw, q, qn, p, &err);
        break;
    default:
        if (!mc_boot_is_command(cmd)) {
            err = MC_PROTO_ERR_UNKNOWN_COMMAND;
        } else if (fw->boot == 0) {
            err = MC_PROTO_ERR_NOT_READY;
        } else {
            len = mc_boot_command(fw->boot, cmd, q, qn, p, MC_FW_RSP_ROOM, &err);
            mc_fw_log_flash(fw, cmd, err, q, p);
        }
        break;
    }
    if (err != MC_PROTO_ERR_OK) {
        len = 0;
    }
    mc_proto_put_u8(fw->rsp, fw->node);
    mc_proto_put_u8(fw->rsp + 1, seq);
    mc_proto_put_u8(fw->rsp + 2, cmd | 0x80u);
    mc_proto_put_u8(fw->rsp + 3, err);
    fw->last_len = mc_proto_seal(fw->rsp, MC_PROTO_RSP_HEADER + len);
    fw->last_valid = 1;
    fw->last_seq = seq;
    fw->last_crc = crc;
    fw->last_t_us = now;
    mc_fw_send(fw, link, fw->rsp, fw->last_len);
    if (fw->reset_requested != 0u) {
        fw->reset_requested = 0u;
        mc_fw_hal_reset(fw->hal);
    }
}

static void mc_fw_uart_framing_error(mc_fw_t *fw)
{
    fw->rx_framing_errors++;
    mc_fw_log(fw, MC_PROTO_EV_FRAMING_ERROR, MC_FW_LINK_UART, (int32_t)fw->rx_framing_errors);
}

static void mc_fw_rx_cobs(mc_fw_t *fw, mc_proto_byte_t b)
{
    uint32_t m = 0;
    int32_t r = mc_proto_cobs_rx_byte(&fw->cobs, b, fw->pkt, &m);
    if (r == 1) {
        mc_fw_handle_packet(fw, MC_FW_LINK_UART, fw->pkt, m);
    } else if (r < 0) {
        mc_fw_uart_framing_error(fw);
    }
}

void mc_fw_rx_uart(mc_fw_t *fw, const mc_proto_byte_t *d, uint32_t n)
{
    uint32_t i, m, ctr;
    uint64_t now = mc_fw_hal_time_us(fw->hal);
    if (n > 0u && (fw->sxi.len > 0u || fw->cobs.len > 0u) && now - fw->uart_t_us > MC_FW_UART_GAP_US) {
        mc_fw_uart_framing_error(fw); /* a stale partial frame: the next byte starts a frame */
        mc_xcp_sxi_rx_reset(&fw->sxi);
        mc_proto_cobs_rx_reset(&fw->cobs);
    }
    if (n > 0u) {
        fw->uart_t_us = now;
    }
    for (i = 0; i < n; i++) {
        mc_proto_byte_t b = (mc_proto_byte_t)(d[i] & 0xFFu);
        int32_t r;
        if (fw->sxi.len == 1u && !mc_xcp_sxi_starts(fw->sxi.buf[0], b)) {
            /* not an SxI frame after all: both bytes are the COBS frame's */
            mc_fw_rx_cobs(fw, fw->sxi.buf[0]);
            mc_xcp_sxi_rx_reset(&fw->sxi);
            mc_fw_rx_cobs(fw, b);
            continue;
        }
        if (fw->sxi.len == 0u && (fw->cobs.len > 0u || fw->cobs.overflow || b == 0u || b > MC_XCP_MAX_CTO)) {
            mc_fw_rx_cobs(fw, b); /* inside a COBS frame, or a byte no SxI frame begins with */
            continue;
        }
        r = mc_xcp_sxi_rx_byte(&fw->sxi, b, &m, &ctr);
        if (r == 1) {
            mc_fw_xcp_command(fw, MC_FW_LINK_UART, ctr, fw->sxi.buf + MC_XCP_SXI_HEADER, m);
        } else if (r < 0) {
            mc_fw_uart_framing_error(fw);
        }
    }
}

void mc_fw_xcp_base(mc_fw_t *fw, uint32_t base, uint32_t epk)
{
    mc_fw_xcp_open(fw, base, epk);
}

void mc_fw_rx_can(mc_fw_t *fw, uint32_t id, const mc_proto_byte_t *d, uint32_t dlc)
{
    int32_t r;
    if (id == MC_PROTO_XCP_CAN_ID_MASTER_BASE + fw->node) {
        mc_fw_xcp_command(fw, MC_FW_LINK_CAN, 0, d, dlc);
        return;
    }
    if (id != MC_PROTO_CAN_REQUEST_BASE + fw->node) {
        return;
    }
    r = mc_proto_can_rx_frame(&fw->can, d, dlc);
    if (r == 1) {
        mc_fw_handle_packet(fw, MC_FW_LINK_CAN, fw->can.buf, fw->can.len);
    } else if (r < 0) {
        fw->rx_framing_errors++;
        mc_fw_log(fw, MC_PROTO_EV_FRAMING_ERROR, MC_FW_LINK_CAN, (int32_t)fw->rx_framing_errors);
    }
}

/* --- control and capture ------------------------------------------------------------------ */

/* capture channel id = axis * MC_PROTO_N_CHANNELS + the channel of that axis (protocol.toml) */
static int64_t mc_fw_channel_code(const mc_fw_t *fw, uint32_t id)
{
    const mc_fw_axis_t *ax = &fw->axis[id / MC_PROTO_N_CHANNELS];
    switch (id % MC_PROTO_N_CHANNELS) {
    case 0: return ax->theta;
    case 1: return ax->theta_ref;
    case 2: return ax->omega;
    case 3: return ax->omega_ref;
    case 4: return ax->iq_ref;
    case 5: return ax->eso.z1;
    case 6: return ax->eso.z2;
    default: return ax->sat;
    }
}

static int32_t mc_fw_to_word(int64_t code, uint32_t shift)
{
    int64_t v = code >> shift; /* floor (mc_fix.h checks >> is arithmetic) */
    return v > INT32_MAX ? INT32_MAX : (v < INT32_MIN ? INT32_MIN : (int32_t)v);
}

static void mc_fw_capture_sample(mc_fw_t *fw)
{
    uint32_t k, base;
    int64_t x;
    if (fw->cap_state != 1u && fw->cap_state != 2u) {
        return;
    }
    if (++fw->cap_dec_count < fw->cap_decimation) {
        return;
    }
    fw->cap_dec_count = 0;
    base = fw->cap_wr * fw->cap_n_ch;
    for (k = 0; k < fw->cap_n_ch; k++) {
        uint32_t c = fw->cap_ch[k];
        fw->ring[base + k] = mc_fw_to_word(mc_fw_channel_code(fw, c), mc_fw_ch_shift[c % MC_PROTO_N_CHANNELS]);
    }
    x = mc_fw_channel_code(fw, fw->cap_trig_ch);
    if (fw->cap_state == 1u) {
        if (fw->cap_filled < fw->cap_len) {
            fw->cap_filled++;
        }
        if (fw->cap_filled > fw->cap_pre) { /* the pre-trigger history is complete */
            int32_t hit = 0;
            if (fw->cap_edge == 3u) {
                hit = 1;
            } else if (fw->cap_prev_valid) {
                int32_t up = fw->cap_prev < fw->cap_level && x >= fw->cap_level;
                int32_t down = fw->cap_prev > fw->cap_level && x <= fw->cap_level;
                hit = fw->cap_edge == 0u ? up : (fw->cap_edge == 1u ? down : (up || down));
            }
            if (hit) {
                fw->cap_state = 2;
                fw->cap_trig_t_us = mc_fw_hal_time_us(fw->hal);
                fw->cap_start = (fw->cap_wr + fw->cap_len - fw->cap_pre) % fw->cap_len;
                fw->cap_post_left = fw->cap_len - fw->cap_pre; /* this sample included */
                mc_fw_log(fw, MC_PROTO_EV_CAPTURE_TRIGGERED, fw->cap_trig_ch, 0);
            }
        }
    }
    fw->cap_prev = x;
    fw->cap_prev_valid = 1;
    fw->cap_wr = (fw->cap_wr + 1u) % fw->cap_len;
    if (fw->cap_state == 2u && --fw->cap_post_left == 0u) {
        uint32_t total = fw->cap_len * fw->cap_n_ch * 4u, b, crc = UINT32_C(0xFFFFFFFF);
        for (b = 0; b < total; b++) {
            mc_proto_byte_t by = (mc_proto_byte_t)mc_fw_cap_byte(fw, b);
            crc = mc_proto_crc32_update(crc, &by, 1u);
        }
        fw->cap_crc32 = ~crc;
        fw->cap_state = 3;
        mc_fw_log(fw, MC_PROTO_EV_CAPTURE_DONE, 0, (int32_t)total);
    }
}

/* One velocity period of one axis: its position loop (its own period), velocity controller and
 * ESO, on its own state and coefficient set only.  MC_FW_SHARED_STATE_BUG (test builds only)
 * makes axis 1 read axis 0's ESO estimate: the fault the six-axis cross-check must catch. */
static void mc_fw_axis_step(mc_fw_axis_t *ax, const mc_fw_axis_t *z2_of, int64_t theta, int64_t omega, int64_t i_q)
{
    ax->theta = theta;
    ax->omega = omega;
    if (ax->motion == 0u) {
        ax->iq_ref = 0;
        ax->sat = 0;
    } else {
        int64_t iq = 0, sat = 0, psat = 0;
        if (ax->motion == 1u) {
            if (ax->pos_div == 0u) {
                mc_pos_pi_step(&ax->pos, &ax->coefs, ax->theta_ref, theta, &ax->omega_ref, &psat);
            }
            ax->pos_div = (ax->pos_div + 1u) % (uint32_t)MC_POSITION_PER_VELOCITY;
        }
        switch (ax->controller) {
        case 1u:
            mc_csmc_step(&ax->csmc, &ax->coefs, ax->omega_ref, omega, &iq, &sat);
            break;
        case 2u:
            mc_vel_pi_step(&ax->vel_pi, &ax->coefs, ax->omega_ref, omega, &iq, &sat);
            break;
        default:
            mc_rcsmc_step(&ax->rcsmc, &ax->coefs, ax->omega_ref, omega, z2_of->eso.z2, &iq, &sat);
            break;
        }
        mc_eso_step(&ax->eso, &ax->coefs, omega, iq, i_q);
        ax->iq_ref = iq;
        ax->sat = sat;
    }
}

void mc_fw_control_step(mc_fw_t *fw, const int64_t *theta, const int64_t *omega, const int64_t *i_q,
                        int64_t *iq_ref)
{
    uint32_t a;
    for (a = 0; a < MC_AXES; a++) {
#if defined(MC_FW_SHARED_STATE_BUG) && MC_AXES > 1
        const mc_fw_axis_t *z2_of = &fw->axis[a == 1u ? 0u : a];
#else
        const mc_fw_axis_t *z2_of = &fw->axis[a];
#endif
        mc_fw_axis_step(&fw->axis[a], z2_of, theta[a], omega[a], i_q[a]);
        iq_ref[a] = fw->axis[a].iq_ref;
    }
    mc_fw_capture_sample(fw);
    /* XCP DAQ of the velocity-loop event: this step's state, after its computation */
    mc_xcp_daq_event(&fw->xcp, MC_XCP_EVENT_VELOCITY_LOOP, mc_fw_xcp_clock(fw));
}
