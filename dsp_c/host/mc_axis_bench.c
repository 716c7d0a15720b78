/*
 * mc_axis_bench.c -- host-only benchmark of one axis step of the DSP outer
 * loops (position PI, RCSMC, ESO), for `valgrind --tool=callgrind`:
 *
 *     mc_axis_bench STEPS
 *
 * Runs STEPS axis steps on pseudo-random inputs (an LCG, so nothing folds);
 * bench/bench_dsp.py runs it at two step counts and takes the difference of
 * the instruction counts per step (start-up cost cancels).
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "mc_eso.h"
#include "mc_pos_pi.h"
#include "mc_rcsmc.h"

static uint64_t lcg(uint64_t *x)
{
    *x = *x * UINT64_C(6364136223846793005) + UINT64_C(1442695040888963407);
    return *x >> 33; /* 31 bits */
}

int main(int argc, char **argv)
{
    mc_pos_pi_t pos;
    mc_rcsmc_t vel;
    mc_eso_t eso;
    const mc_dsp_coefs_t coefs = MC_DSP_COEFS_DEFAULT;
    uint64_t x = 1;
    int64_t k, steps, w_ref, sat, iq, sum = 0;
    if (argc != 2) {
        fprintf(stderr, "usage: mc_axis_bench STEPS\n");
        return 2;
    }
    steps = strtoll(argv[1], NULL, 10);
    mc_pos_pi_reset(&pos);
    mc_rcsmc_reset(&vel);
    mc_eso_reset(&eso);
    for (k = 0; k < steps; k++) {
        int64_t theta_ref = (int64_t)lcg(&x) - (INT64_C(1) << 30);
        int64_t theta = theta_ref + ((int64_t)(lcg(&x) & 0xffff) - 0x8000);
        int64_t w = (int64_t)lcg(&x) - (INT64_C(1) << 30);
        int64_t i_q = (int64_t)(lcg(&x) & 0xffff) - 0x8000; /* the measured input's current */
        mc_pos_pi_step(&pos, &coefs, theta_ref, theta, &w_ref, &sat);
        mc_rcsmc_step(&vel, &coefs, w_ref, w, eso.z2, &iq, &sat);
        mc_eso_step(&eso, &coefs, w, iq, i_q);
        sum += iq + sat;
    }
    printf("%lld\n", (long long)sum);
    return 0;
}
