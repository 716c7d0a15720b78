/*
 * mc_fw_axes_bench.c -- host-only benchmark of the firmware's control period of all MC_AXES
 * axes (mc_fw_control_step: per axis position PI at its rate, velocity controller, ESO, then the
 * capture check), for `valgrind --tool=callgrind`:
 *
 *     mc_fw_axes_bench CONTROLLER STEPS
 *
 * CONTROLLER 0 rcsmc, 1 csmc, 2 pi (MC_FW_CTRL_*).  Every axis runs a position motion with that
 * controller on pseudo-random measurements (an LCG, so nothing folds).  bench/bench_dsp.py runs
 * it at two step counts and takes the difference of the instruction counts per period (start-up
 * cost cancels); built once per system (its generated headers: firmware_model.build.axes).
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "mc_fw.h"
#include "mc_fw_hal.h"

static uint64_t lcg(uint64_t *x)
{
    *x = *x * UINT64_C(6364136223846793005) + UINT64_C(1442695040888963407);
    return *x >> 33; /* 31 bits */
}

static uint64_t mc_fw_axes_bench_t_us;

/* mc_fw_hal_uart_tx, mc_fw_hal_can_tx: dsp_c/bsp/mc_fw_hal_mute.c */

uint64_t mc_fw_hal_time_us(void *hal)
{
    (void)hal;
    return mc_fw_axes_bench_t_us;
}

void mc_fw_hal_reset(void *hal)
{
    (void)hal;
}

static mc_fw_t fw;

int main(int argc, char **argv)
{
    uint64_t x = 1;
    int64_t k, steps, sum = 0;
    int64_t theta[MC_AXES], omega[MC_AXES], i_q[MC_AXES], iq_ref[MC_AXES];
    uint32_t a, controller;
    if (argc != 3) {
        fprintf(stderr, "usage: mc_fw_axes_bench CONTROLLER STEPS\n");
        return 2;
    }
    controller = (uint32_t)strtoul(argv[1], NULL, 10);
    steps = strtoll(argv[2], NULL, 10);
    mc_fw_init(&fw, NULL, MC_PROTO_NODE_DEFAULT, 10000u);
    for (a = 0; a < MC_AXES; a++) {
        if (mc_fw_motion_start(&fw, a, MC_FW_MODE_POSITION, controller, INT64_C(1) << 16) != 0) {
            fprintf(stderr, "motion_start refused\n");
            return 1;
        }
    }
    for (k = 0; k < steps; k++) {
        for (a = 0; a < MC_AXES; a++) {
            theta[a] = (int64_t)(lcg(&x) & 0x3ffff) - 0x20000;          /* +-1 turn */
            omega[a] = (int64_t)(lcg(&x) & 0x3ffffff) - 0x2000000;      /* +-1/32 of full speed */
            i_q[a] = (int64_t)(lcg(&x) & 0xffff) - 0x8000;              /* +-1/4 of full current */
        }
        mc_fw_axes_bench_t_us += 100u;
        mc_fw_control_step(&fw, theta, omega, i_q, iq_ref);
        for (a = 0; a < MC_AXES; a++) {
            sum += iq_ref[a];
        }
    }
    printf("%lld\n", (long long)sum);
    return 0;
}
