/*
 * mc_fw_board.c -- the firmware linked as a board's image: one mc_fw_t at a fixed address,
 * the global mc_fw_board, so that a calibration tool reaches the parameter table
 * (mc_fw_board.axis[a].param[k], MC_PROTO_PARAMS order) and the outer-loop state
 * (mc_fw_board.axis[a].theta_ref, ..., mc_fw_board.axis[a].eso.z2: the words of mc_fw_loop_state)
 * by address.  hilkit a2l fills the A2L's
 * addresses from the DWARF of this image (hil/a2l.py), and its ADDR_EPK from the image's symbol
 * mc_fw_epk (the firmware's EPK, a constant of mc_fw.c, which every image links).
 *
 * mc_fw.c keeps no globals (the caller owns every mc_fw_t: the emulated board runs several); a
 * target's main owns its one instance as this file does.  The HAL here is the smallest that
 * links and runs: transmitted bytes are dropped, time advances one velocity period per step.
 * Host-only file.
 */
#include <stddef.h>
#include <stdint.h>

#include "mc_fw.h"
#include "mc_fw_hal.h"
#include "mc_params.h"

/** The board's one firmware instance: what the A2L's addresses point into. */
mc_fw_t mc_fw_board;

/* The velocity-loop rate (the spec's rates.velocity_loop_hz: mc_params.h has no rates in Hz),
 * given by the build: -DMC_FW_BOARD_SAMPLE_HZ=10000u */
#ifndef MC_FW_BOARD_SAMPLE_HZ
#error "build with -DMC_FW_BOARD_SAMPLE_HZ=<velocity-loop rate in Hz>u"
#endif

static uint64_t mc_fw_board_t_us;

/* mc_fw_hal_uart_tx, mc_fw_hal_can_tx: dsp_c/bsp/mc_fw_hal_mute.c (no link) */

uint64_t mc_fw_hal_time_us(void *hal)
{
    (void)hal;
    return mc_fw_board_t_us;
}

void mc_fw_hal_reset(void *hal)
{
    (void)hal;
}

int main(void)
{
    int64_t theta[MC_AXES] = { 0 }, omega[MC_AXES] = { 0 }, i_q[MC_AXES] = { 0 }, iq_ref[MC_AXES];
    mc_fw_init(&mc_fw_board, NULL, MC_PROTO_NODE_DEFAULT, MC_FW_BOARD_SAMPLE_HZ);
    mc_fw_board_t_us += 1000000u / MC_FW_BOARD_SAMPLE_HZ;
    mc_fw_control_step(&mc_fw_board, theta, omega, i_q, iq_ref);
    return mc_fw_board.axis[0].motion == 0u ? 0 : 1;
}
