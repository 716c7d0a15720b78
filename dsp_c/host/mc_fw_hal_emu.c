/*
 * mc_fw_hal_emu.c -- the HAL of the emulated board: transmitted bytes and CAN frames go to
 * buffers that the host process (hil/emulator.py, ctypes) drains, and time is whatever the
 * host sets (simulated time).  Also the ctypes entry points of the emulated board.
 *
 * Host-only file (it is the board's "hardware"); the firmware proper is mc_fw.c + the DSP
 * blocks, unchanged.
 */
#include <stddef.h>
#include <stdint.h>

#include "mc_fw.h"
#include "mc_fw_hal.h"
#include "mc_params.h"

#define MC_FW_EMU_UART_BUF 16384u
#define MC_FW_EMU_CAN_BUF 1024u

typedef struct {
    mc_fw_t fw;
    uint64_t t_us;
    mc_proto_byte_t uart[MC_FW_EMU_UART_BUF];
    uint32_t uart_len;
    uint32_t can_id[MC_FW_EMU_CAN_BUF];
    uint32_t can_dlc[MC_FW_EMU_CAN_BUF];
    mc_proto_byte_t can_data[MC_FW_EMU_CAN_BUF * 8u];
    uint32_t can_n;
    uint32_t overflows; /**< bytes / frames the host did not drain in time */
    uint32_t reset_pending; /**< mc_fw_hal_reset was called: the host restarts the board */
    /* flash: a byte array the host owns (it survives a reset of the board) */
    mc_proto_byte_t *flash;
    uint32_t flash_size;
    uint32_t flash_faults; /**< fault injection: this many next programs leave one byte unprogrammed */
    uint32_t flash_programs, flash_erases;
    mc_boot_flash_t flash_ops;
    mc_boot_t boot;
} mc_fw_emu_t;

uint32_t mc_fw_hal_uart_tx(void *hal, const mc_proto_byte_t *d, uint32_t n)
{
    mc_fw_emu_t *e = (mc_fw_emu_t *)hal;
    uint32_t i;
    if (n > MC_FW_EMU_UART_BUF - e->uart_len) {
        e->overflows++;
        return 0;
    }
    for (i = 0; i < n; i++) {
        e->uart[e->uart_len++] = d[i];
    }
    return 1u;
}

uint32_t mc_fw_hal_can_tx(void *hal, uint32_t id, const mc_proto_byte_t *d, uint32_t dlc)
{
    mc_fw_emu_t *e = (mc_fw_emu_t *)hal;
    uint32_t i;
    if (e->can_n >= MC_FW_EMU_CAN_BUF || dlc > 8u) {
        e->overflows++;
        return 0;
    }
    e->can_id[e->can_n] = id;
    e->can_dlc[e->can_n] = dlc;
    for (i = 0; i < dlc; i++) {
        e->can_data[e->can_n * 8u + i] = d[i];
    }
    e->can_n++;
    return 1u;
}

uint64_t mc_fw_hal_time_us(void *hal)
{
    return ((mc_fw_emu_t *)hal)->t_us;
}

void mc_fw_hal_reset(void *hal)
{
    ((mc_fw_emu_t *)hal)->reset_pending = 1u;
}

/* --- the flash seam (mc_boot.h): NOR semantics on the host's byte array ------------------- */

static int32_t mc_fw_emu_flash_read(void *ctx, uint32_t addr, mc_proto_byte_t *d, uint32_t n)
{
    mc_fw_emu_t *e = (mc_fw_emu_t *)ctx;
    uint32_t i;
    if (addr > e->flash_size || n > e->flash_size - addr) {
        return -1;
    }
    for (i = 0; i < n; i++) {
        d[i] = e->flash[addr + i];
    }
    return 0;
}

static int32_t mc_fw_emu_flash_erase(void *ctx, uint32_t addr)
{
    mc_fw_emu_t *e = (mc_fw_emu_t *)ctx;
    uint32_t i, a0 = addr - addr % MC_BOOT_SECTOR;
    if (a0 + MC_BOOT_SECTOR > e->flash_size) {
        return -1;
    }
    for (i = 0; i < MC_BOOT_SECTOR; i++) {
        e->flash[a0 + i] = 0xFFu;
    }
    e->flash_erases++;
    return 0;
}

static int32_t mc_fw_emu_flash_program(void *ctx, uint32_t addr, const mc_proto_byte_t *d, uint32_t n)
{
    mc_fw_emu_t *e = (mc_fw_emu_t *)ctx;
    uint32_t i, skip = n;
    if (addr > e->flash_size || n > e->flash_size - addr) {
        return -1;
    }
    if (e->flash_faults > 0u) { /* a weak cell: the first byte that clears bits stays as it was */
        e->flash_faults--;
        for (i = 0; i < n && skip == n; i++) {
            if ((d[i] & 0xFFu) != 0xFFu) {
                skip = i;
            }
        }
    }
    for (i = 0; i < n; i++) {
        if (i != skip) {
            e->flash[addr + i] = (mc_proto_byte_t)(e->flash[addr + i] & d[i] & 0xFFu); /* bits 1 -> 0 only */
        }
    }
    e->flash_programs++;
    return 0;
}

/* --- ctypes entry points ------------------------------------------------------------------ */

uint32_t mc_fw_emu_sizeof(void);
void mc_fw_emu_xcp_base(mc_fw_emu_t *e, uint32_t base, uint32_t epk);
void mc_fw_emu_init(mc_fw_emu_t *e, uint32_t node, uint32_t sample_hz);
void mc_fw_emu_set_time_us(mc_fw_emu_t *e, uint64_t t_us);
void mc_fw_emu_rx_uart(mc_fw_emu_t *e, const mc_proto_byte_t *d, uint32_t n);
void mc_fw_emu_rx_can(mc_fw_emu_t *e, uint32_t id, const mc_proto_byte_t *d, uint32_t dlc);
int64_t mc_fw_emu_step(mc_fw_emu_t *e, uint64_t t_us, int64_t theta, int64_t omega, int64_t i_q);
uint32_t mc_fw_emu_take_uart(mc_fw_emu_t *e, mc_proto_byte_t *out, uint32_t max);
uint32_t mc_fw_emu_take_can(mc_fw_emu_t *e, uint32_t *ids, uint32_t *dlcs, mc_proto_byte_t *data, uint32_t max);
uint32_t mc_fw_emu_overflows(const mc_fw_emu_t *e);
uint32_t mc_fw_emu_reset_due(const mc_fw_emu_t *e);
void mc_fw_emu_read_params(const mc_fw_emu_t *e, int64_t *out);
uint32_t mc_fw_emu_n_params(void);
uint32_t mc_fw_emu_flash_bytes(void);
void mc_fw_emu_boot(mc_fw_emu_t *e, mc_proto_byte_t *flash, uint32_t size);
void mc_fw_emu_flash_fault(mc_fw_emu_t *e, uint32_t n);
uint32_t mc_fw_emu_flash_counts(const mc_fw_emu_t *e, uint32_t *erases);
uint32_t mc_fw_emu_spec_hash32(void);
uint32_t mc_fw_emu_build_hash32(void);
int32_t mc_fw_emu_motion_start(mc_fw_emu_t *e, uint32_t mode, uint32_t controller, int64_t target);
void mc_fw_emu_motion_stop(mc_fw_emu_t *e);
int32_t mc_fw_emu_set_reference(mc_fw_emu_t *e, int64_t theta_ref, int64_t omega_ref);
uint32_t mc_fw_emu_loop_state(const mc_fw_emu_t *e, int64_t *words, uint32_t max_words);
int32_t mc_fw_emu_param_write(mc_fw_emu_t *e, uint32_t hash, uint32_t first, uint32_t count, const int64_t *codes);
uint32_t mc_fw_emu_coefs(const mc_fw_emu_t *e, int64_t *out);
uint32_t mc_fw_emu_axis_coefs(const mc_fw_emu_t *e, uint32_t axis, int64_t *out);
uint32_t mc_fw_emu_axes(void);
void mc_fw_emu_step_axes(mc_fw_emu_t *e, uint64_t t_us, const int64_t *theta, const int64_t *omega, const int64_t *i_q,
                         int64_t *iq_ref);
int32_t mc_fw_emu_axis_motion_start(mc_fw_emu_t *e, uint32_t axis, uint32_t mode, uint32_t controller,
                                    int64_t target, int64_t iq_hold);
int32_t mc_fw_emu_axis_motion_stop(mc_fw_emu_t *e, uint32_t axis);
uint32_t mc_fw_emu_axis_motion(const mc_fw_emu_t *e, uint32_t axis);
int32_t mc_fw_emu_axis_set_reference(mc_fw_emu_t *e, uint32_t axis, int64_t theta_ref, int64_t omega_ref);
void mc_fw_emu_set_reference_axes(mc_fw_emu_t *e, const int64_t *theta_ref, const int64_t *omega_ref, int32_t *err);
int32_t mc_fw_emu_axis_param_write(mc_fw_emu_t *e, uint32_t axis, uint32_t hash, uint32_t first, uint32_t count,
                                   const int64_t *codes);
uint32_t mc_fw_emu_loop_state_axes(const mc_fw_emu_t *e, int64_t *words, uint32_t max_words);
void mc_fw_emu_period_axes(mc_fw_emu_t *e, uint64_t t_us, const int64_t *theta_ref, const int64_t *omega_ref,
                           const int64_t *theta, const int64_t *omega, const int64_t *i_q, int64_t *iq_ref,
                           int64_t *words, uint32_t max_words);
uint32_t mc_fw_emu_axis_loop_state(const mc_fw_emu_t *e, uint32_t axis, int64_t *words, uint32_t max_words);
void mc_fw_emu_board_period_axes(mc_fw_emu_t *e, uint64_t t_us, const int64_t *theta_ref, const int64_t *omega_ref,
                                 const int64_t *theta, const int64_t *omega, const int64_t *i_q, int64_t *iq_ref,
                                 int64_t *words, uint32_t max_words);
void mc_fw_emu_read_params_axes(const mc_fw_emu_t *e, int64_t *out);
void mc_fw_emu_step_n(mc_fw_emu_t *e, uint32_t n, uint64_t t_us, const int64_t *theta, const int64_t *omega,
                      const int64_t *i_q, int64_t *iq_ref);
void mc_fw_emu_set_reference_n(mc_fw_emu_t *e, uint32_t n, const int64_t *theta_ref, const int64_t *omega_ref,
                               int32_t *err);
uint32_t mc_fw_emu_loop_state_n(const mc_fw_emu_t *e, uint32_t n, int64_t *words, uint32_t max_words);
uint32_t mc_fw_emu_xcp_daq_counts(const mc_fw_emu_t *e, uint32_t *overloads);

uint32_t mc_fw_emu_sizeof(void)
{
    return (uint32_t)sizeof(mc_fw_emu_t);
}

void mc_fw_emu_init(mc_fw_emu_t *e, uint32_t node, uint32_t sample_hz)
{
    e->t_us = 0;
    e->uart_len = 0;
    e->can_n = 0;
    e->overflows = 0;
    e->reset_pending = 0;
    e->flash = 0;
    e->flash_size = 0;
    e->flash_faults = e->flash_programs = e->flash_erases = 0;
    mc_fw_init(&e->fw, e, node, sample_hz);
}

/* the XCP window's address: the board image's mc_fw_board, so the A2L's addresses reach the
 * emulated board's members (the host's mc_fw_t has the image's layout: the same gcc); the EPK's:
 * the image's mc_fw_epk, the A2L's ADDR_EPK */
void mc_fw_emu_xcp_base(mc_fw_emu_t *e, uint32_t base, uint32_t epk)
{
    mc_fw_xcp_base(&e->fw, base, epk);
}

void mc_fw_emu_set_time_us(mc_fw_emu_t *e, uint64_t t_us)
{
    e->t_us = t_us;
}

void mc_fw_emu_rx_uart(mc_fw_emu_t *e, const mc_proto_byte_t *d, uint32_t n)
{
    mc_fw_rx_uart(&e->fw, d, n);
}

void mc_fw_emu_rx_can(mc_fw_emu_t *e, uint32_t id, const mc_proto_byte_t *d, uint32_t dlc)
{
    mc_fw_rx_can(&e->fw, id, d, dlc);
}

/* one period with axis 0 measured (the protocol's one axis); any other axis of the build at
 * rest (theta 0, omega 0, i_q 0) */
int64_t mc_fw_emu_step(mc_fw_emu_t *e, uint64_t t_us, int64_t theta, int64_t omega, int64_t i_q)
{
    int64_t th[MC_AXES] = { 0 }, w[MC_AXES] = { 0 }, cur[MC_AXES] = { 0 }, iq[MC_AXES];
    th[0] = theta;
    w[0] = omega;
    cur[0] = i_q;
    e->t_us = t_us;
    mc_fw_control_step(&e->fw, th, w, cur, iq);
    return iq[0];
}

uint32_t mc_fw_emu_take_uart(mc_fw_emu_t *e, mc_proto_byte_t *out, uint32_t max)
{
    uint32_t n = e->uart_len < max ? e->uart_len : max, i;
    for (i = 0; i < n; i++) {
        out[i] = e->uart[i];
    }
    for (i = n; i < e->uart_len; i++) {
        e->uart[i - n] = e->uart[i];
    }
    e->uart_len -= n;
    return n;
}

uint32_t mc_fw_emu_take_can(mc_fw_emu_t *e, uint32_t *ids, uint32_t *dlcs, mc_proto_byte_t *data, uint32_t max)
{
    uint32_t n = e->can_n < max ? e->can_n : max, i, k;
    for (i = 0; i < n; i++) {
        ids[i] = e->can_id[i];
        dlcs[i] = e->can_dlc[i];
        for (k = 0; k < 8u; k++) {
            data[i * 8u + k] = e->can_data[i * 8u + k];
        }
    }
    for (i = n; i < e->can_n; i++) {
        e->can_id[i - n] = e->can_id[i];
        e->can_dlc[i - n] = e->can_dlc[i];
        for (k = 0; k < 8u; k++) {
            e->can_data[(i - n) * 8u + k] = e->can_data[i * 8u + k];
        }
    }
    e->can_n -= n;
    return n;
}

/** 1 when the firmware asked for a reset and every answer queued before it has been taken
 * (a board resets once its transmitters have drained). */
uint32_t mc_fw_emu_reset_due(const mc_fw_emu_t *e)
{
    return e->reset_pending != 0u && e->uart_len == 0u && e->can_n == 0u ? 1u : 0u;
}

uint32_t mc_fw_emu_overflows(const mc_fw_emu_t *e)
{
    return e->overflows;
}

void mc_fw_emu_read_params(const mc_fw_emu_t *e, int64_t *out)
{
    uint32_t k;
    for (k = 0; k < MC_PROTO_N_PARAMS; k++) {
        out[k] = e->fw.axis[0].param[k];
    }
}

uint32_t mc_fw_emu_n_params(void)
{
    return MC_PROTO_N_PARAMS;
}

uint32_t mc_fw_emu_flash_bytes(void)
{
    return MC_BOOT_FLASH_BYTES;
}

/** After mc_fw_emu_init: the bootloader on the host's flash array (size MC_BOOT_FLASH_BYTES),
 * selecting the image to run, attached to the firmware. */
void mc_fw_emu_boot(mc_fw_emu_t *e, mc_proto_byte_t *flash, uint32_t size)
{
    e->flash = flash;
    e->flash_size = size;
    e->flash_faults = 0;
    e->flash_ops.ctx = e;
    e->flash_ops.read = mc_fw_emu_flash_read;
    e->flash_ops.erase = mc_fw_emu_flash_erase;
    e->flash_ops.program = mc_fw_emu_flash_program;
    mc_boot_init(&e->boot, &e->flash_ops, MC_BOOT_TARGET_DSP);
    mc_fw_attach_boot(&e->fw, &e->boot);
}

void mc_fw_emu_flash_fault(mc_fw_emu_t *e, uint32_t n)
{
    e->flash_faults = n;
}

uint32_t mc_fw_emu_flash_counts(const mc_fw_emu_t *e, uint32_t *erases)
{
    *erases = e->flash_erases;
    return e->flash_programs;
}

/** The XCP slave's DAQ counts since power-on: DTOs queued (returned) and *overloads, DTOs lost to
 * a full CAN buffer. */
uint32_t mc_fw_emu_xcp_daq_counts(const mc_fw_emu_t *e, uint32_t *overloads)
{
    *overloads = e->fw.xcp.daq_overloads;
    return e->fw.xcp.daq_dtos;
}

/* --- the outer loops without the protocol (SIL: firmware_model/sim/firmware.py) ------------ */

/** MC_PARAMS_SPEC_HASH32 as compiled in: the spec the header was generated from. */
uint32_t mc_fw_emu_spec_hash32(void)
{
    return MC_PARAMS_SPEC_HASH32;
}

/** MC_PARAMS_BUILD_HASH32 as compiled in: the host refuses Params of another build. */
uint32_t mc_fw_emu_build_hash32(void)
{
    return MC_PARAMS_BUILD_HASH32;
}

/* the one-axis forms act on axis 0 (hil/emulator.py, DspFirmwareC, compiled_loop.py) */
int32_t mc_fw_emu_motion_start(mc_fw_emu_t *e, uint32_t mode, uint32_t controller, int64_t target)
{
    return mc_fw_motion_start(&e->fw, 0u, mode, controller, target);
}

void mc_fw_emu_motion_stop(mc_fw_emu_t *e)
{
    (void)mc_fw_motion_stop(&e->fw, 0u);
}

int32_t mc_fw_emu_set_reference(mc_fw_emu_t *e, int64_t theta_ref, int64_t omega_ref)
{
    return mc_fw_set_reference(&e->fw, 0u, theta_ref, omega_ref);
}

uint32_t mc_fw_emu_loop_state(const mc_fw_emu_t *e, int64_t *words, uint32_t max_words)
{
    return mc_fw_loop_state(&e->fw, 0u, words, max_words);
}

int32_t mc_fw_emu_param_write(mc_fw_emu_t *e, uint32_t hash, uint32_t first, uint32_t count, const int64_t *codes)
{
    return mc_fw_param_write(&e->fw, 0u, hash, first, count, codes);
}

/** The running coefficient set of axis (mc_fw_axis_t.coefs) as MC_DSP_N_COEFS int64 words,
 * field order; returns the word count, 0 for no such axis. */
uint32_t mc_fw_emu_axis_coefs(const mc_fw_emu_t *e, uint32_t axis, int64_t *out)
{
    uint32_t k = 0;
    if (axis >= MC_AXES) {
        return 0;
    }
#define MC_FW_EMU_COEF(NAME, field) out[k++] = e->fw.axis[axis].coefs.field;
    MC_DSP_COEFS(MC_FW_EMU_COEF)
#undef MC_FW_EMU_COEF
    return k;
}

uint32_t mc_fw_emu_coefs(const mc_fw_emu_t *e, int64_t *out)
{
    return mc_fw_emu_axis_coefs(e, 0u, out);
}

/* --- every axis of one board (SIL of a system: DspFirmwareAxesC) ------------------------------
 * theta, omega, i_q, iq_ref: MC_AXES codes, axis order; words: axis a's loop state at
 * a * max_words; out (params): axis a's table at a * MC_PROTO_N_PARAMS. */

uint32_t mc_fw_emu_axes(void)
{
    return MC_AXES;
}

void mc_fw_emu_step_axes(mc_fw_emu_t *e, uint64_t t_us, const int64_t *theta, const int64_t *omega, const int64_t *i_q,
                         int64_t *iq_ref)
{
    e->t_us = t_us;
    mc_fw_control_step(&e->fw, theta, omega, i_q, iq_ref);
}

int32_t mc_fw_emu_axis_motion_start(mc_fw_emu_t *e, uint32_t axis, uint32_t mode, uint32_t controller,
                                    int64_t target, int64_t iq_hold)
{
    return mc_fw_motion_start_hold(&e->fw, axis, mode, controller, target, iq_hold);
}

int32_t mc_fw_emu_axis_motion_stop(mc_fw_emu_t *e, uint32_t axis)
{
    return mc_fw_motion_stop(&e->fw, axis);
}

/** The motion of axis (0 off, 1 position, 2 velocity; 0 outside the build): the emulated
 * arm's brakes (hil/arm_board.py) hold while an axis is off. */
uint32_t mc_fw_emu_axis_motion(const mc_fw_emu_t *e, uint32_t axis)
{
    return axis < MC_AXES ? e->fw.axis[axis].motion : 0u;
}

int32_t mc_fw_emu_axis_set_reference(mc_fw_emu_t *e, uint32_t axis, int64_t theta_ref, int64_t omega_ref)
{
    return mc_fw_set_reference(&e->fw, axis, theta_ref, omega_ref);
}

/** mc_fw_set_reference of every axis: err[a] per axis. */
void mc_fw_emu_set_reference_axes(mc_fw_emu_t *e, const int64_t *theta_ref, const int64_t *omega_ref, int32_t *err)
{
    uint32_t a;
    for (a = 0; a < MC_AXES; a++) {
        err[a] = mc_fw_set_reference(&e->fw, a, theta_ref[a], omega_ref[a]);
    }
}

int32_t mc_fw_emu_axis_param_write(mc_fw_emu_t *e, uint32_t axis, uint32_t hash, uint32_t first, uint32_t count,
                                   const int64_t *codes)
{
    return mc_fw_param_write(&e->fw, axis, hash, first, count, codes);
}

/** Every axis's loop state; returns the words per axis (0: max_words too small). */
uint32_t mc_fw_emu_loop_state_axes(const mc_fw_emu_t *e, int64_t *words, uint32_t max_words)
{
    uint32_t a, m = 0;
    for (a = 0; a < MC_AXES; a++) {
        m = mc_fw_loop_state(&e->fw, a, words + (size_t)a * max_words, max_words);
        if (m == 0u) {
            return 0;
        }
    }
    return m;
}

/* One velocity period of every axis as a compiled loop runs it (firmware_model/sim/compiled_arm.py):
 * the set-points (mc_fw_set_reference; a refused one leaves that axis's reference, as the host's
 * set_reference does), the control step at t_us, then every axis's loop-state words (rows of
 * max_words). */
void mc_fw_emu_period_axes(mc_fw_emu_t *e, uint64_t t_us, const int64_t *theta_ref, const int64_t *omega_ref,
                           const int64_t *theta, const int64_t *omega, const int64_t *i_q, int64_t *iq_ref,
                           int64_t *words, uint32_t max_words)
{
    uint32_t a;
    for (a = 0; a < MC_AXES; a++) {
        (void)mc_fw_set_reference(&e->fw, a, theta_ref[a], omega_ref[a]);
    }
    mc_fw_emu_step_axes(e, t_us, theta, omega, i_q, iq_ref);
    (void)mc_fw_emu_loop_state_axes(e, words, max_words);
}

/* mc_fw_emu_period_axes of a board: its set-points are the ones its requests gave it, so
 * theta_ref / omega_ref are not applied (the same signature: one compiled loop calls either) */
void mc_fw_emu_board_period_axes(mc_fw_emu_t *e, uint64_t t_us, const int64_t *theta_ref, const int64_t *omega_ref,
                                 const int64_t *theta, const int64_t *omega, const int64_t *i_q, int64_t *iq_ref,
                                 int64_t *words, uint32_t max_words)
{
    (void)theta_ref;
    (void)omega_ref;
    mc_fw_emu_step_axes(e, t_us, theta, omega, i_q, iq_ref);
    (void)mc_fw_emu_loop_state_axes(e, words, max_words);
}

uint32_t mc_fw_emu_axis_loop_state(const mc_fw_emu_t *e, uint32_t axis, int64_t *words, uint32_t max_words)
{
    return mc_fw_loop_state(&e->fw, axis, words, max_words);
}

/** Every axis's parameter table. */
void mc_fw_emu_read_params_axes(const mc_fw_emu_t *e, int64_t *out)
{
    uint32_t a, k;
    for (a = 0; a < MC_AXES; a++) {
        for (k = 0; k < MC_PROTO_N_PARAMS; k++) {
            out[(size_t)a * MC_PROTO_N_PARAMS + k] = e->fw.axis[a].param[k];
        }
    }
}

/* Batched forms over an array of n boards (one ctypes call per step of a batch, not per
 * board): element i takes theta[i], omega[i], i_q[i] ... and writes iq_ref[i], err[i], or the words
 * i*max_words .. of its loop state. */

void mc_fw_emu_step_n(mc_fw_emu_t *e, uint32_t n, uint64_t t_us, const int64_t *theta, const int64_t *omega,
                      const int64_t *i_q, int64_t *iq_ref)
{
    uint32_t i;
    for (i = 0; i < n; i++) {
        iq_ref[i] = mc_fw_emu_step(e + i, t_us, theta[i], omega[i], i_q[i]);
    }
}

void mc_fw_emu_set_reference_n(mc_fw_emu_t *e, uint32_t n, const int64_t *theta_ref, const int64_t *omega_ref,
                               int32_t *err)
{
    uint32_t i;
    for (i = 0; i < n; i++) {
        err[i] = mc_fw_set_reference(&e[i].fw, 0u, theta_ref[i], omega_ref[i]);
    }
}

uint32_t mc_fw_emu_loop_state_n(const mc_fw_emu_t *e, uint32_t n, int64_t *words, uint32_t max_words)
{
    uint32_t i, m = 0;
    for (i = 0; i < n; i++) {
        m = mc_fw_loop_state(&e[i].fw, 0u, words + (size_t)i * max_words, max_words);
        if (m == 0u) {
            return 0;
        }
    }
    return m;
}
