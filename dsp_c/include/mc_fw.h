/*
 * mc_fw.h -- the bench firmware of MC_AXES axes: protocol handler, parameter tables, triggered
 * capture into a RAM ring, event log, and per axis the outer loops (position PI, RCSMC / CSMC /
 * PI velocity controller, ESO) calling the mc_* DSP blocks.
 *
 * Axes: MC_AXES (1 .. 6) and each axis's power-on parameter table come from the generated
 * mc_axes.h (hilkit gen: one axis for a drive spec, one per joint for a system spec; every axis
 * of one build hash, MC_PARAMS_BUILD_HASH32, checked at compile time).  Each axis has its own
 * mc_fw_axis_t: parameter table, coefficient set, motion, references and block states; axes
 * share no state.  mc_fw_control_step takes MC_AXES positions, speeds and measured currents i_q
 * and returns MC_AXES current references; per axis, in order 0 .. MC_AXES-1, its position loop (every
 * MC_POSITION_PER_VELOCITY-th period of its own motion) and its velocity controller and ESO.
 * The motion, parameter and loop-state functions take an axis index (outside 0 .. MC_AXES-1:
 * MC_PROTO_ERR_BAD_ARGUMENT, nothing changed).
 *   The bench protocol (mc_proto, hil/protocol.toml, version 4) addresses the axes: status,
 * param_read / param_write, motion_start / motion_stop / motion_set carry an axis field, and
 * the capture channels are numbered per axis (id = axis * MC_PROTO_N_CHANNELS + channel, so
 * one capture mixes axes); an axis outside 0 .. MC_AXES-1 is bad_argument, nothing changed.
 * identify reports MC_AXES.  Reset is refused while any axis moves; XCP calibrates every axis's
 * table (a DOWNLOAD inside one axis's param[], refused while that axis moves; the A2L of a
 * system names them NAME_axisK).
 *
 * Everything lives in one mc_fw_t the caller owns (no malloc, no globals); the board
 * reaches the outside world only through the HAL seam of mc_fw_hal.h (bytes out on RS485,
 * frames out on CAN, time).  The board's main loop calls
 *     mc_fw_rx_uart() / mc_fw_rx_can()   for received bytes / frames (any context that
 *                                        does not preempt mc_fw_control_step),
 *     mc_fw_control_step()               once per velocity-loop period (10 kHz); it also
 *                                        samples the XCP DAQ lists of that event.
 * On the emulated board (dsp_c/host/mc_fw_hal_emu.c, hil/emulator.py) Python calls them and
 * owns simulated time.
 *
 * Parameters: each axis's table param[] holds every coefficient code (mc_params.h, order of
 * mc_proto_defs.h MC_PROTO_PARAMS), its joint's (mc_axes.h) at power-on.  A write (the param_write
 * command, mc_fw_param_write) is checked -- build hash, table range, no motion running, every
 * code inside its format, all or nothing -- and an accepted one is applied at once to
 * coefs, the axis's mc_dsp_coefs_t its DSP blocks read every step: the next motion runs with
 * the written gains.  Formats stay compile-time (MC_<NAME>_FMT, the datapath contract), so any
 * in-format code keeps every intermediate within 63 bits.  Writes stay refused during a
 * motion of that axis: a set changed between steps of a running loop would need bumpless transfer of the
 * integrators (and a shadow/active copy against a torn set); not needed for a bench retune.
 *   Read-only in effect (stored and read back, applied by nothing on the DSP): the FPGA
 * coefficients (target fpga: pwm_period, dead_time, adc_offset, adc_scale, cur_kp,
 * cur_ki_ts, clarke_inv_sqrt3, svpwm_gain, v_limit, pole_pairs, enc_speed_gain; the FPGA
 * takes them from mc_params_pkg).  Not parameters at all, fixed at build time: power_table
 * (alpha: a written rcsmc_c0 / rcsmc_c0_ts must be of the same alpha), moving_average_len
 * and the loop-rate ratios.  cur_limit is converted to iq_sum every step, so a written limit acts.
 * Codes that derive from one gain (csmc_c2 and csmc_c2_ts, eso_g_ts and inv_g_ts, ...) are
 * written independently: a consistent set comes from one spec (firmware_model.spec.params).
 * The write carries a build hash, which must be the firmware's own (MC_PARAMS_BUILD_HASH32:
 * firmware_model.build.build_hash, over what the build fixes -- every format, the
 * table codes, rates and sizes, and the codes of the non-runtime (FPGA) coefficients -- but
 * not the runtime DSP codes): a set derived from a spec that differs only in runtime gains
 * carries the same build hash and is accepted; one of another build is refused.  identify
 * reports both hashes (MC_PARAMS_SPEC_HASH32 names the spec compiled in), param_read the
 * build hash.
 *   XCP DOWNLOAD (a calibration tool, by the A2L's addresses) is the second way in, through the
 * same check and apply (mc_fw_param_apply in mc_fw.c): the slave stages the bytes of successive
 * DOWNLOADs and passes whole int64 codes of param[] at once (mc_xcp.h); the runtime DSP entries
 * only (an FPGA entry, READ_ONLY in the A2L: ERR_WRITE_PROTECTED); then table range, no motion
 * (ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE), every code in its format (ERR_OUT_OF_RANGE), all or
 * nothing, applied to coefs.  Every other byte of mc_fw_t stays read-only.  There is no build
 * hash in a DOWNLOAD: what the hash guards (formats, tables, FPGA codes) is what the A2L was
 * generated from, and the guard for it is the EPK: mc_fw_epk ("hilkit mc_fw <version> build
 * <build hash32 in hex>"), which the A2L of hilkit a2l carries as MOD_PAR EPK with its address
 * ADDR_EPK.  A calibration tool reads the board's EPK at CONNECT (SHORT_UPLOAD at ADDR_EPK, or
 * GET_ID + UPLOAD) and refuses to calibrate with an A2L whose EPK differs.  That check is the
 * tool's: the firmware does not refuse a DOWNLOAD from a master that never read the EPK (ASAM
 * does not ask it to); a master that skips the check writes in-format codes, possibly to the
 * wrong entries, and the FPGA codes (those the hash covers) are never written over XCP.
 */
#ifndef MC_FW_H
#define MC_FW_H

#include <stdint.h>

#include "mc_boot.h"
#include "mc_csmc.h"
#include "mc_eso.h"
#include "mc_pos_pi.h"
#include "mc_proto.h"
#include "mc_rcsmc.h"
#include "mc_vel_pi.h"
#include "mc_xcp.h"

/* The axis count and each axis's parameter table: the generated mc_axes.h (a build of another
 * system compiles against its own generated mc_params.h and mc_axes.h: firmware_model.build.axes) */
#include "mc_axes.h"

#ifdef __cplusplus
extern "C" {
#endif

#define MC_FW_VERSION_MAJOR 0u
#define MC_FW_VERSION_MINOR 1u
#define MC_FW_VERSION_PATCH 0u
/** The same version as text, MAJOR.MINOR.PATCH (in mc_fw_epk; tests/test_calibration.py checks
 * it against the numbers above, which identify reports) */
#define MC_FW_VERSION_STRING "0.1.0"

/** The build's identification, the XCP slave's strings (mc_xcp.h), each NUL-terminated: the EPK
 * "hilkit mc_fw <MC_FW_VERSION_STRING> build <MC_PARAMS_BUILD_HASH32 as 8 hex digits>" (so the
 * constant read as a C string is the EPK); the A2L's name "mc_fw_<version>_<hash digits>", GET_ID
 * type 1, which hilkit a2l writes as the A2L's MODULE name (a tool that looks the A2L up by it
 * finds the file written as <name>.a2l); the event names (MC_XCP_EVENT_NAMES).  One global
 * constant of the firmware, at a fixed link address (the A2L's ADDR_EPK); XCP reads it by GET_ID,
 * GET_DAQ_EVENT_INFO and by SHORT_UPLOAD at that address (mc_fw_xcp_base). */
extern const char mc_fw_epk[];

/** Capture RAM: 32-bit words (channels interleaved).  A board with less RAM builds with
 * -DMC_FW_RING_WORDS=N (identify reports it; the host sizes captures from it). */
#ifndef MC_FW_RING_WORDS
#define MC_FW_RING_WORDS 16384u
#endif
/** Capture channel ids of the build: every channel of every axis (a capture holds at most
 * this many columns). */
#define MC_FW_CAP_CHANNELS (MC_PROTO_N_CHANNELS * MC_AXES)
/** Event log entries kept (a ring). */
#define MC_FW_LOG_LEN 64u
/** A repeated (seq, crc) is answered from the reply cache only this soon after the
 * first answer (a host retries within its timeout; a new host may reuse a seq later). */
#define MC_FW_REPLY_CACHE_US UINT64_C(1000000)
/** Links a request can arrive on (the answer goes back on the same one). */
#define MC_FW_LINK_UART 0u
#define MC_FW_LINK_CAN 1u
/** A partial frame on the RS485 link (SxI or COBS) whose last byte came longer ago than this is
 * dropped (a framing error) before the next byte is read: SxI frames carry no delimiter, so after
 * a lost or corrupted byte the link's silence is what restores the frame boundary -- a lost byte
 * costs the master one timeout, not the alignment of every later frame.  Far above a byte's time
 * on the wire and a host's jitter, below a master's timeout (the A2L's T1, 200 ms). */
#ifndef MC_FW_UART_GAP_US
#define MC_FW_UART_GAP_US UINT64_C(100000)
#endif

typedef struct {
    uint32_t t_us;
    uint32_t event;
    uint32_t arg16;
    int32_t arg;
} mc_fw_log_t;

/** One axis of the DSP: its parameter table, the coefficient set its loops run with, its motion
 * and its outer-loop state.  Axes share nothing but the protocol and the capture (mc_fw_t). */
typedef struct {
    /* parameters */
    int64_t param[MC_PROTO_N_PARAMS];
    mc_dsp_coefs_t coefs; /**< what the DSP blocks run with: the dsp codes of param[] */

    /* motion and outer loops */
    uint32_t motion;     /**< 0 off, 1 position step, 2 velocity step */
    uint32_t controller; /**< 0 rcsmc, 1 csmc, 2 pi */
    uint32_t pos_div;
    int64_t theta_ref, omega_ref, theta, omega, iq_ref, sat;
    mc_pos_pi_t pos;
    mc_rcsmc_t rcsmc;
    mc_csmc_t csmc;
    mc_vel_pi_t vel_pi;
    mc_eso_t eso;
} mc_fw_axis_t;

typedef struct {
    void *hal;    /**< passed to every mc_fw_hal_* call */
    uint32_t node;
    uint32_t sample_hz; /**< rate of mc_fw_control_step (the velocity loop) */

    /* links */
    mc_proto_cobs_rx_t cobs;
    mc_proto_can_rx_t can;
    mc_proto_byte_t pkt[MC_PROTO_COBS_MAX];
    mc_proto_byte_t rsp[MC_PROTO_MAX_PACKET];
    mc_proto_byte_t frame[MC_PROTO_COBS_MAX + 1u];
    uint32_t rx_packets, rx_crc_errors, rx_framing_errors, tx_packets;
    /* reply cache: the last answer, for a repeated (seq, crc) */
    uint32_t last_valid, last_seq, last_crc, last_len;
    uint64_t last_t_us;
    uint32_t reset_requested; /**< the reset command was accepted: restart after its answer */

    /* the axes, 0 .. MC_AXES-1 (mc_axes.h), stepped in that order */
    mc_fw_axis_t axis[MC_AXES];

    /* capture (channels of any axis: id = axis * MC_PROTO_N_CHANNELS + channel) */
    uint32_t cap_state; /**< 0 idle, 1 armed, 2 triggered, 3 done */
    uint32_t cap_ch[MC_FW_CAP_CHANNELS];
    uint32_t cap_n_ch, cap_trig_ch, cap_edge, cap_decimation, cap_dec_count;
    uint32_t cap_pre, cap_len, cap_wr, cap_filled, cap_post_left, cap_start, cap_crc32;
    int32_t cap_prev_valid;
    int64_t cap_level, cap_prev;
    uint64_t cap_trig_t_us;
    int32_t ring[MC_FW_RING_WORDS];

    /* log */
    mc_fw_log_t log[MC_FW_LOG_LEN];
    uint32_t log_next;

    /* bootloader (mc_boot.c), NULL: none (flash commands answer not_ready) */
    mc_boot_t *boot;

    /* XCP slave (mc_xcp.c) on CAN and on SxI over the RS485 link: its window is this mc_fw_t,
     * read-only but for DOWNLOAD into the runtime entries of param[] (see the parameter paragraph
     * above); DAQ lists sample it at the velocity-loop event (its DTOs on the session's link, a
     * full transmit queue an overload).  One session: its link is the link of the last XCP
     * command (xcp_link, MC_FW_LINK_*). */
    mc_xcp_t xcp;
    uint32_t xcp_link;
    mc_xcp_sxi_rx_t sxi;  /**< the XCP-on-SxI frame being received on the RS485 link */
    uint64_t uart_t_us;   /**< when the RS485 link's last byte came */
    uint32_t sxi_tx_ctr;  /**< the CTR of the slave's next SxI frame (responses and DTOs) */
} mc_fw_t;

/** Power-on state: every axis's table from mc_axes.h, loops off, capture idle, a boot log entry. */
void mc_fw_init(mc_fw_t *fw, void *hal, uint32_t node, uint32_t sample_hz);
/** Attach the bootloader (after mc_boot_init): flash commands, the running image in identify. */
void mc_fw_attach_boot(mc_fw_t *fw, mc_boot_t *boot);
/** The XCP addresses of this instance and of the EPK (the link addresses of the board's mc_fw_t
 * and of mc_fw_epk, as the A2L has them): XCP address base + k is byte k of *fw, epk + k byte k
 * of mc_fw_epk.  After mc_fw_init: base 0, epk sizeof(mc_fw_t). */
void mc_fw_xcp_base(mc_fw_t *fw, uint32_t base, uint32_t epk);
/** Bytes received on the RS485 link: the bench protocol's COBS frames and XCP on SxI, frame by
 * frame.  At a frame boundary (the link's start, a COBS delimiter, the end of an SxI frame) the
 * bytes L, 0 with 1 <= L <= MC_XCP_MAX_CTO begin an SxI frame (mc_xcp_sxi_starts: LEN's high
 * byte 0), anything else a COBS frame: COBS never puts a 0 inside a frame and a bench packet is
 * never empty, so no bench frame begins so.  An SxI command is answered in SxI on this link;
 * a bench request in COBS.  Between frames either protocol may follow (one master at a time on
 * the link: the answers are not told apart by the host's reader but by what it asked).  A
 * partial frame older than MC_FW_UART_GAP_US is dropped. */
void mc_fw_rx_uart(mc_fw_t *fw, const mc_proto_byte_t *d, uint32_t n);
/** One classical CAN frame received: the bench protocol's (MC_PROTO_CAN_REQUEST_BASE + node) or
 * an XCP command (MC_PROTO_XCP_CAN_ID_MASTER_BASE + node, answered on ..._SLAVE_BASE + node);
 * frames on other ids are ignored. */
void mc_fw_rx_can(mc_fw_t *fw, uint32_t id, const mc_proto_byte_t *d, uint32_t dlc);
/** One velocity-loop period of every axis: theta[a] (MC_FMT_POSITION), omega[a] (MC_FMT_OMEGA)
 * and i_q[a] (MC_FMT_I_DQ) measured on axis a, a = 0 .. MC_AXES-1 -- the FPGA's words of one
 * current-loop period: its encoder's position and speed and its Park output of the currents
 * sampled with that encoder count (the ESO reads i_q when eso_input is 2, measured); writes
 * iq_ref[a] (MC_FMT_IQ_REF) for its current loop; then runs the capture, then the XCP DAQ of the
 * velocity-loop event (this step's state). */
void mc_fw_control_step(mc_fw_t *fw, const int64_t *theta, const int64_t *omega, const int64_t *i_q,
                        int64_t *iq_ref);
/** Write codes[0 .. count-1] to parameters first .. of axis (the core of the param_write
 * command): returns 0 (written and applied to the axis's coefs), or MC_PROTO_ERR_BAD_ARGUMENT
 * (no such axis), _HASH_MISMATCH (hash is not MC_PARAMS_BUILD_HASH32), _BAD_ARGUMENT (outside
 * the table), _BUSY (a motion of the axis runs), _RANGE (a code outside its format), checked in
 * that order; nothing changed on an error.  codes is read only on success of the first checks. */
int32_t mc_fw_param_write(mc_fw_t *fw, uint32_t axis, uint32_t hash, uint32_t first, uint32_t count,
                          const int64_t *codes);
/** Handle one raw packet from link (exposed for the fuzz runner). */
void mc_fw_handle_packet(mc_fw_t *fw, uint32_t link, const mc_proto_byte_t *pkt, uint32_t n);

/* --- the outer loops without the protocol (software-in-the-loop, firmware_model/sim/firmware.py) --- */

/** mc_fw_motion_start modes (the motion_start request's mode byte). */
#define MC_FW_MODE_POSITION 0u /**< step of theta_ref; the position PI makes omega_ref */
#define MC_FW_MODE_VELOCITY 1u /**< step of omega_ref */
/** mc_fw_motion_start controllers (the request's controller byte, mc_fw_axis_t.controller). */
#define MC_FW_CTRL_RCSMC 0u
#define MC_FW_CTRL_CSMC 1u
#define MC_FW_CTRL_PI 2u

/** int64 words of a struct made only of int64_t fields (sizeof counts chars: 16-bit on C28x). */
#define MC_FW_WORDS(type) ((uint32_t)(sizeof(type) / sizeof(int64_t)))
/** Words written by mc_fw_loop_state per axis: 7 scalars, then the block states. */
#define MC_FW_LOOP_STATE_WORDS                                                                    \
    (7u + MC_FW_WORDS(mc_pos_pi_t) + MC_FW_WORDS(mc_rcsmc_t) + MC_FW_WORDS(mc_csmc_t) +           \
     MC_FW_WORDS(mc_vel_pi_t) + MC_FW_WORDS(mc_eso_t))

/** Start a motion of axis (the core of the motion_start command): mode MC_FW_MODE_*,
 * controller MC_FW_CTRL_*, target in MC_FMT_POSITION (position) or MC_FMT_OMEGA (velocity,
 * |target| <= max code so that -target exists).  Resets the axis's loop states; position:
 * theta_ref = target, omega_ref = 0 until the position PI runs; velocity: omega_ref = target,
 * theta_ref = the last measured theta.  Returns 0, or MC_PROTO_ERR_BAD_ARGUMENT (no such axis,
 * or a bad mode, controller or target; nothing changed). */
int32_t mc_fw_motion_start(mc_fw_t *fw, uint32_t axis, uint32_t mode, uint32_t controller, int64_t target);
/** mc_fw_motion_start holding the torque of iq_hold (MC_FMT_IQ_REF) from the first step: a brake
 * release with the load's torque fed forward (a joint held against gravity).  iq_ref = iq_hold,
 * and the velocity controller remembers it -- the RCSMC through the ESO's disturbance estimate,
 * z2 = -(eso_g_ts * iq_hold) (HALF_UP, SAT, negated with SAT: the disturbance iq_hold balances
 * at rest), the CSMC and the PI through their integral s1 = iq_hold (exact in
 * MC_FMT_INTEGRATOR).  iq_hold = 0 is mc_fw_motion_start.  Returns 0, or
 * MC_PROTO_ERR_BAD_ARGUMENT (iq_hold outside its format, or mc_fw_motion_start's; nothing
 * changed).  The bit-true twin: DspFirmwareModel.motion_start(..., hold). */
int32_t mc_fw_motion_start_hold(mc_fw_t *fw, uint32_t axis, uint32_t mode, uint32_t controller, int64_t target,
                                int64_t iq_hold);
/** Stop the motion of axis (the motion_stop command): its loops reset, its iq_ref 0 from now on.
 * Returns 0, or MC_PROTO_ERR_BAD_ARGUMENT (no such axis; nothing changed). */
int32_t mc_fw_motion_stop(mc_fw_t *fw, uint32_t axis);
/** A streamed set-point of axis during its running motion, without a loop reset (the
 * controllers see a reference change, with its feed-forward): position mode takes theta_ref,
 * velocity mode omega_ref; the other is ignored but must be valid too.  Returns 0;
 * MC_PROTO_ERR_BAD_ARGUMENT (no such axis), MC_PROTO_ERR_NOT_READY when no motion of the axis
 * runs, MC_PROTO_ERR_RANGE when theta_ref is outside MC_FMT_POSITION or |omega_ref| > max code
 * of MC_FMT_OMEGA; the references are unchanged on an error. */
int32_t mc_fw_set_reference(mc_fw_t *fw, uint32_t axis, int64_t theta_ref, int64_t omega_ref);
/** The outer-loop state of axis as MC_FW_LOOP_STATE_WORDS int64 words: theta_ref, omega_ref,
 * theta, omega, iq_ref, sat, pos_div, then the words of pos, rcsmc, csmc, vel_pi, eso (each
 * struct's fields in order, the layout of the Python models' state_to_words).  Returns the word
 * count, or 0 (nothing written) when max_words is too small or there is no such axis. */
uint32_t mc_fw_loop_state(const mc_fw_t *fw, uint32_t axis, int64_t *words, uint32_t max_words);

#ifdef __cplusplus
}
#endif

#endif /* MC_FW_H */
