/*
 * mc_plant_ideal.h -- the emulated board's ideal-current plant in C, for a board image that
 * carries its own plant (the qemu-m3 target): the Python plant of the host-built board
 * (hil/emulator.py IdealCurrentPlant) operation for operation, so both hand the firmware the
 * same (position, omega, i_q) codes bit for bit.
 *
 * iq = iq_ref (an ideal current loop), w' = (kt iq - T_load - B w) / J integrated exactly over
 * each velocity period with iq held; the codes are the exact angle and speed rounded half to
 * even (Python's round) and saturated; the measured current i_q is the iq_ref held over the
 * period that just ended (zero at power-on and after a restart: the inverter was off), resized
 * HALF_UP, SAT to MC_FMT_I_DQ as the FPGA converts its reference.  The constants come from the Python plant itself
 * (mc_plant_ideal_params.h, written by hil/qemu_m3.py from the spec), exp(-B/J dt) among them:
 * the C uses IEEE double + - * / and compares only -- correctly rounded on the host's SSE2
 * and in the Cortex-M3's soft-float (libgcc) alike, where a libm exp() would not be the same
 * function.  Build with -ffp-contract=off (no fused multiply-add).
 */
#ifndef MC_PLANT_IDEAL_H
#define MC_PLANT_IDEAL_H

#include <stdint.h>

typedef struct {
    double w;     /**< mechanical speed, rad/s */
    double theta; /**< mechanical angle, rad, multi-turn */
    int64_t iq;   /**< the current flowing: the iq_ref code held (MC_FMT_IQ_REF) */
} mc_plant_ideal_t;

/** At rest at angle 0 (the host board's plant at power-on). */
void mc_plant_ideal_init(mc_plant_ideal_t *p);
/** The board restarts: no current (the rotor turns on). */
void mc_plant_ideal_power_cut(mc_plant_ideal_t *p);
/** The (position, omega, i_q) codes the firmware reads now. */
void mc_plant_ideal_codes(const mc_plant_ideal_t *p, int64_t *theta, int64_t *omega, int64_t *i_q);
/** One velocity period with iq = iq_ref held (iq_ref code of MC_FMT_IQ_REF). */
void mc_plant_ideal_step(mc_plant_ideal_t *p, int64_t iq_ref);

#endif /* MC_PLANT_IDEAL_H */
