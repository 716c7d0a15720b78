"""The drive's firmware in closed loop with the float plant: the modes of
``hilkit sim --mode`` beside ``float`` (sim.run_float).

=========  ==========================================  =======================================
mode       DSP (position PI, velocity controller, ESO)  FPGA (encoder, current loop, SVPWM)
=========  ==========================================  =======================================
fixed      bit-true Python model (sim.firmware)          bit-true Python model (mc_current_loop)
sil        the firmware C built by gcc (mc_fw.c)         bit-true Python model
cosim      model or C (``dsp=``)                         the VHDL in GHDL through cocotb
=========  ==========================================  =======================================

One loop (:func:`firmware_loop`) serves them all: a generator that owns
time, the plant and the DSP, and hands the FPGA's inputs out once per
current-loop period (``yield``) to whoever runs the FPGA -- the model here
(:func:`drive`), the VHDL inside a cocotb test (firmware_model/sim/cosim_loop.py)
-- and takes its outputs and state back.  The plant is the same float code
in every mode (plant.sense_batch / apply_period_batch), so the loop stays
bit-identical as long as the firmware is: the lock-step test runs the
paper's experiments in the three modes and asserts equal traces.

Timing per PWM period n, as sim.run_float (the float reference):

1. sensors at the period's start: ADC codes of i_a, i_b and the encoder
   count (plant.sense_batch: the float kernel's ADC and encoder);
2. every ``velocity_per_current``-th period the DSP's iq_ref of its last
   step is latched into the FPGA's reference register (takes effect now);
3. the FPGA runs once per current-loop period on the sensor codes:
   encoder -> omega, position; current PI -> compares;
4. every velocity period the DSP steps on the FPGA's omega (plus the
   scenario's feedback noise, quantised to omega codes), position and i_q
   (its Park output of this period: the currents sampled in step 1, with the
   encoder count that closes omega's window; the ESO reads it when
   dsp.eso_input is measured);
5. the compares of the last current period set the inverter's duty
   (cmp / pwm_period) over this PWM period, and the plant advances.

Trace: the float reference's signals (sim.SIGNALS, SI units, so
``hilkit compare`` can set the two side by side; ``sigma`` is not formed by
the bit-true blocks) from the codes, one row per PWM period, plus every
integer the firmware holds or exchanges, unit ``code``: the sensor codes
(``adc_a``, ``adc_b``, ``enc_count``), ``fpga.<output>`` and
``fpga.<state word>`` (mc_current_loop) and ``dsp.<loop state word>``
(sim.firmware: ``dsp.omega`` is what the DSP read, feedback noise included); meta ``formats`` gives each
code signal's (S, I, F) and ``lsb`` each SI signal's resolution.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Collection, Generator
from typing import Any

import numpy as np

from firmware_model.build import accept
from firmware_model.fpga.mc_current_loop import mc_current_loop
from firmware_model.mc_fix import monitor, to_code, to_real, unmonitored
from firmware_model.plant.drive import (
    PlantParams,
    apply_period_batch,
    dq_of,
    drive_plants,
    plant_rows,
    sense_batch,
)
from firmware_model.sim import float_loop as sim
from firmware_model.sim.scenario import Scenario
from firmware_model.sim.trace import Trace
from firmware_model.spec.params import Params
from firmware_model.spec.schema import RPM, Spec

MODES = ("float", "fixed", "sil", "cosim")
DSP_IMPLEMENTATIONS = ("model", "c")
#: how the bit-true models run: compiled (the closed loop traced into one numba kernel:
#: sim.compiled_loop) or numpy (the models as written, stepped from Python: the reference)
ENGINES = ("compiled", "numpy")
#: loop-state prefix of each velocity controller's words (sim.firmware)
CONTROLLER_STATE = {"rcsmc": "rcsmc", "csmc": "csmc", "pi": "vel_pi"}


def make_dsp(impl: str, params: Params, batch: int = 1, engine: str = "numpy"):
    """The DSP outer loops: ``impl`` "model" (bit-true Python, its blocks run by ``engine``)
    or "c" (gcc-built mc_fw.c)."""
    from firmware_model.sim.firmware import DspFirmwareC, DspFirmwareModel

    if impl == "model":
        return DspFirmwareModel(params, batch, engine=engine)
    if impl == "c":
        return DspFirmwareC(params, batch)
    raise ValueError(f"DSP implementation {impl!r} (known: {', '.join(DSP_IMPLEMENTATIONS)})")


class DrivePlant:
    """The float plant behind the hardware's sensors and inverter, one PWM
    period at a time, for a batch of drives: :meth:`sense` gives the FPGA's
    sensor inputs at the period's start, :meth:`advance` runs the period at
    the compares last given to :meth:`set_compares` (zero volts before any)."""

    def __init__(
        self, spec: Spec, params: Params, pp: PlantParams, batch: int = 1, plants: list[PlantParams] | None = None
    ):
        """``pp``: the inverter's (and, without ``plants``, every drive's) parameters;
        ``plants``: one PlantParams per drive (a Monte Carlo batch)."""
        sens = spec["sensors"]
        self.adc_bits, self.adc_fs = sens["adc_bits"], sens["adc_full_scale_a"]
        self.enc_bits = sens["encoder_bits"]
        self.enc_lsb = 2 * math.pi / 2**self.enc_bits
        self.t_pwm = 1.0 / spec["rates"]["pwm_hz"]
        self.period = params.coefs["pwm_period"].code
        self.pp, self.prm = pp, plant_rows(plants or [pp] * batch)
        self.x = np.zeros((batch, 4))  # plant.I_D, I_Q, OMEGA, THETA
        self._adc, self._enc, self._i_abc = np.zeros((batch, 2)), np.zeros(batch), np.zeros((batch, 3))
        self.duty = np.full((batch, 3), 0.5)  # zero volts, as the float loop's v = 0
        self.v_ab = np.zeros((batch, 2))  # the voltage the inverter applied over the last period

    def sense(self) -> dict[str, np.ndarray]:
        """adc_a, adc_b, enc_count codes (batch,) now (the float kernel's ADC and encoder)."""
        sense_batch(self.x, self.prm, self.adc_bits, self.adc_fs, self.enc_lsb, self._adc, self._enc, self._i_abc)
        adc = self._adc.astype(np.int64)
        return {"adc_a": adc[:, 0], "adc_b": adc[:, 1], "enc_count": self._enc.astype(np.int64) % (1 << self.enc_bits)}

    def set_compares(self, out: dict) -> None:
        """The FPGA's compares: the inverter's duty (cmp / pwm_period) from the next period on."""
        self.duty = np.stack([out["cmp_a"], out["cmp_b"], out["cmp_c"]], axis=1) / self.period

    def advance(self, t_load) -> None:
        """This PWM period: the inverter at the held duty (with the currents sensed at its
        start: dead time), then the plant, with the load torque ``t_load`` (N m, or (batch,))."""
        tl = np.broadcast_to(np.asarray(t_load, np.float64), (self.x.shape[0],)).copy()
        apply_period_batch(
            self.x, self.duty, self._i_abc, tl, self.prm, self.pp.vdc_v, self.pp.dead_time_s, self.t_pwm, 1, self.v_ab
        )


def firmware_loop(
    spec: Spec,
    scenario: Scenario,
    controller: str,
    dsp,
    params: Params,
    batch: int = 1,
    first: int = 0,
    signals: Collection[str] | None = None,
) -> Generator[dict, tuple[dict, dict], Trace]:
    """The closed loop of ``scenario`` with ``controller`` on the DSP ``dsp``
    (sim.firmware interface); yields the FPGA inputs (mc_current_loop port
    name -> codes (batch,)) once per current-loop period and expects
    ``(outputs, state words)`` back (mc_current_loop port / state name ->
    codes (batch,)).  ``first``: the batch is drives ``first ..`` of a larger one.  Returns the
    trace (see the module doc), of the signals ``signals`` only when given."""
    rates, pp, plant, n_steps, t_axis, is_position, ref, load, noise_code, noise_hold = _loop_setup(
        spec, scenario, params, batch, first
    )
    dsp.motion_start("position" if is_position else "velocity", controller, ref[0].copy())
    kept = yield from firmware_periods(
        plant, lambda n: plant.advance(load[n]), dsp, ref, is_position, noise_code, noise_hold, rates,
        params.signals["omega"].fmt, n_steps,
    )  # fmt: skip
    codes, xs, iq, vab = kept
    raw = raw_records(codes, xs, iq, vab, np.broadcast_to(load[:, None], iq.shape))
    return _firmware_trace(
        spec, scenario, controller, params, pp, rates, t_axis, raw, list(codes), batch, first, signals
    )  # fmt: skip


def firmware_periods(
    plant, advance, dsp, ref, is_position: bool, noise_code, noise_hold: int, rates: dict, w_fmt, n_steps: int
) -> Generator[dict, tuple[dict, dict], tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray]]:
    """PWM periods 0 .. n_steps-1 of a firmware loop (the module doc's order) whose motion
    ``dsp`` has started: ``plant`` senses (DrivePlant.sense) and takes the compares
    (set_compares), ``advance(n)`` runs period n's plant; ``ref`` (n, batch) the set-points
    (position or omega codes).  Yields the FPGA inputs as :func:`firmware_loop` does; returns
    what it kept per period: (codes {name: (n, batch)}, plant states (n, batch, 4), active
    iq_ref (n, batch), applied voltages (n, batch, 2))."""
    cur_div = rates["pwm_hz"] // rates["current_loop_hz"]
    vel_div = rates["pwm_hz"] // rates["velocity_loop_hz"]
    x = plant.x
    zeros = np.zeros(x.shape[0], np.int64)
    dsp_state = dsp.loop_state()
    iq_next = iq_active = dsp_state["iq_ref"]  # the FPGA's reference register: the DSP's last iq_ref
    # the FPGA's outputs and state words: bound at n = 0, the first current-loop period
    out: dict[str, np.ndarray]
    st: dict[str, np.ndarray]
    # per period only the raw values are kept (the plant state and the integers); the SI
    # signals are formed from them once, after the loop
    xs, iq_rec, vab = [], [], []
    codes: dict[str, list[np.ndarray]] = {}

    def put(name, v):
        codes.setdefault(name, []).append(v)

    for n in range(n_steps):
        sensed = plant.sense()
        if n % vel_div == 0:
            iq_active = iq_next
        if n % cur_div == 0:
            out, st = yield {**sensed, "i_d_ref": zeros, "i_q_ref": iq_active}
        if n % vel_div == 0:
            k = n // vel_div
            omega_in = np.clip(out["omega"] + noise_code[k // noise_hold], w_fmt.min_code, w_fmt.max_code)
            if is_position:
                dsp.set_reference(ref[n].copy(), zeros)
            else:
                dsp.set_reference(zeros, ref[n].copy())
            iq_next = dsp.control_step(out["position"], omega_in, out["i_q"])
            dsp_state = dsp.loop_state()
        xs.append(x.copy())
        iq_rec.append(iq_active)
        for name, v in sensed.items():
            put(name, v)
        for name, v in out.items():
            put("fpga." + name, v)
        for name, v in st.items():
            put("fpga." + name, np.array(v))
        for name, v in dsp_state.items():
            put("dsp." + name, v)
        # --- the inverter over this period at the compares of the last period; then this period's ---
        advance(n)
        vab.append(plant.v_ab.copy())
        if n % cur_div == 0:
            plant.set_compares(out)
    return {k: np.stack(v) for k, v in codes.items()}, np.stack(xs), np.stack(iq_rec), np.stack(vab)


def _loop_setup(spec: Spec, scenario: Scenario, params: Params, batch: int, first: int):
    """What a firmware loop starts from: (rates, the inverter's PlantParams, the DrivePlant,
    periods, time axis, whether a position scenario, then :func:`_setpoints`)."""
    rates = sim.loop_rates(spec)
    base = PlantParams.of(spec)
    pp = base.perturbed(scenario.rs_scale, scenario.j_scale, scenario.b_scale)
    plant = DrivePlant(spec, params, pp, batch, drive_plants(base, scenario, batch, first))
    scenario.check(spec)
    n_steps = scenario.periods(rates["pwm_hz"])
    t_axis = np.arange(n_steps) * (1.0 / rates["pwm_hz"])
    return (rates, pp, plant, n_steps, t_axis, scenario.kind == "position",
            *_setpoints(scenario, params, rates, t_axis, batch, first))  # fmt: skip


def compiled_run(
    spec: Spec,
    scenario: Scenario,
    controller: str,
    params: Params,
    impl: str,
    batch: int = 1,
    first: int = 0,
    signals: Collection[str] | None = None,
) -> Trace:
    """Fixed (``impl`` "model") or sil ("c") as one compiled kernel
    (firmware_model.sim.compiled_loop): the same trace as ``drive(firmware_loop(...))`` with the
    numpy models.  ``signals``: the kernel records only what these need (records_for)."""
    from firmware_model.compiled.kernel import full_reset

    rates, pp, plant, n_steps, t_axis, is_position, ref, load, noise_code, noise_hold = _loop_setup(
        spec, scenario, params, batch, first
    )
    fpga = fpga_top(params)
    dsp = make_dsp(impl, params, batch, "numpy")
    loop = _compiled_loop(fpga, dsp, rates)
    record = None if signals is None else records_for(params, pp, controller, signals)
    dsp.motion_start("position" if is_position else "velocity", controller, ref[0].copy())
    state = full_reset(fpga, loop.kernel.fpga_layout, batch)
    raw = loop.run(
        state, dsp, plant, ref[:, 0], load, noise_code, noise_hold, is_position, n_steps, params.signals["omega"].fmt,
        record,
    )  # fmt: skip
    raw["t_load"] = np.broadcast_to(load[:, None], (n_steps, batch))
    return _firmware_trace(
        spec, scenario, controller, params, pp, rates, t_axis, raw, code_names(params), batch, first, signals
    )


_LOOPS: dict = {}
_TOPS: dict[int, tuple[Params, mc_current_loop]] = {}


def fpga_top(params: Params) -> mc_current_loop:
    """The FPGA top's model of ``params``, built once per Params object (it holds no run state;
    per object, as sim.firmware.block_set)."""
    hit = _TOPS.get(id(params))
    if hit is None or hit[0] is not params:
        with unmonitored():  # its constants are not the run's ranges
            hit = _TOPS[id(params)] = (params, mc_current_loop(params))
        while len(_TOPS) > 32:
            del _TOPS[next(iter(_TOPS))]
    return hit[1]


def _compiled_loop(fpga, dsp, rates):
    """The CompiledLoop of these models and rates (and range monitor), built once per process
    (the trace and the disk cache lookup are ~1 s)."""
    from firmware_model.sim.compiled_loop import CompiledLoop

    cur_div = rates["pwm_hz"] // rates["current_loop_hz"]
    vel_div = rates["pwm_hz"] // rates["velocity_loop_hz"]
    mon = monitor()  # a loop traced under a range monitor carries its probes
    key = (
        mon and tuple(mon.fmts),
        type(dsp).__name__,
        dsp.params.spec_hash,
        tuple(c.code for c in dsp.params.coefs.values()),
        cur_div,
        vel_div,
    )
    if key not in _LOOPS:
        _LOOPS[key] = CompiledLoop(fpga, dsp, cur_div, vel_div)
    return _LOOPS[key]


def _setpoints(scenario: Scenario, params: Params, rates: dict, t_axis: np.ndarray, batch: int, first: int):
    """The scenario's reference as codes per PWM period (n, batch), its load torque (N m) per
    period, the feedback noise as ``omega`` codes per noise sample and its hold (velocity
    periods)."""
    d, sig = params.derived, params.signals
    w_fmt, n_steps = sig["omega"].fmt, len(t_axis)
    if scenario.kind == "position":  # degrees -> turns in `position` codes
        ref = to_code(scenario.reference(t_axis) / 360.0, sig["position"].fmt)
    else:  # rpm -> omega codes
        ref = to_code(scenario.reference(t_axis) * RPM / d.w_base_rad_s, w_fmt)
    vel_div = rates["pwm_hz"] // rates["velocity_loop_hz"]
    noise, noise_hold = sim.feedback_noise(scenario, rates["velocity_loop_hz"], n_steps // vel_div, batch, first)
    return (
        np.broadcast_to(ref[:, None], (n_steps, batch)),
        scenario.load(t_axis).astype(np.float64),
        to_code(noise / d.w_base_rad_s, w_fmt),
        noise_hold,
    )


def _firmware_trace(
    spec: Spec,
    scenario: Scenario,
    controller: str,
    params: Params,
    pp: PlantParams,
    rates: dict,
    t_axis: np.ndarray,
    raw: dict[str, np.ndarray],
    codes: list[str],
    batch: int,
    first: int,
    signals: Collection[str] | None = None,
) -> Trace:
    """The trace of a firmware loop from what it kept per period: ``raw``
    (:func:`raw_records`, (n, batch) each), whose code signals are ``codes`` in the trace's
    order; the SI signals are formed here, once.  ``signals``: only these (None: all)."""
    d, sig = params.derived, params.signals
    w_fmt, iq_fmt = sig["omega"].fmt, sig["iq_ref"].fmt
    v_fmt, i_fmt = sig["v_dq"].fmt, sig["i_dq"].fmt
    w_rpm = d.w_base_rad_s / RPM
    si = si_signals(params, pp, controller, raw, signals)
    kept = {k: raw[k] for k in codes if signals is None or k in signals}
    out = {k: (v[:, 0] if batch == 1 else v) for k, v in {**si, **kept}.items()}
    units = {k: sim.SIGNALS.get(k, "code") for k in out}
    fmts = code_formats(params)
    meta = {
        "scenario": scenario.name,
        "controller": controller,
        "batch": batch,
        "spec": spec.path,
        "spec_sha256": params.spec_hash,
        "t_pwm_s": 1.0 / rates["pwm_hz"],
        "rates_hz": dict(rates),
        "record_div": 1,
        "formats": {k: [f.s, f.i, f.f] for k, f in fmts.items()},
        "lsb": {
            "w_ref": w_rpm * float(w_fmt.lsb),
            "omega_meas": w_rpm * float(w_fmt.lsb),
            "e": d.w_base_rad_s / RPM * float(sig["omega_err"].fmt.lsb),
            "iq_ref": d.i_base_a * float(iq_fmt.lsb),
            "v_d": d.v_base_v * float(v_fmt.lsb),
            "v_q": d.v_base_v * float(v_fmt.lsb),
            "i_dq_measured": d.i_base_a * float(i_fmt.lsb),
        },
    }
    if first:
        meta["first"] = first
    if scenario.spread:
        meta["plant_scales"] = {k: v.tolist() for k, v in scenario.plant_scales(batch, first).items()}
    return Trace(t_axis, out, units, meta)


def code_formats(params: Params) -> dict:
    """The (S, I, F) format of each code signal a firmware trace names in its meta."""
    sig = params.signals
    th_fmt, w_fmt = sig["position"].fmt, sig["omega"].fmt
    fmts = {
        "adc_a": sig["adc_code"].fmt,
        "adc_b": sig["adc_code"].fmt,
        "enc_count": sig["theta_mech"].fmt,
        "dsp.iq_ref": sig["iq_ref"].fmt,
        "dsp.omega": w_fmt,
        "dsp.omega_ref": w_fmt,
        "dsp.theta": th_fmt,
        "dsp.theta_ref": th_fmt,
    }
    top = fpga_top(params)
    fmts.update({f"fpga.{port}": top.fmt(s) for port, s in top.OUTPUTS})
    return fmts


#: the raw values a firmware loop keeps per period beside its codes (see firmware_periods):
#: the plant state at the period's start, the active iq_ref, the voltage applied over it
RAW_PLANT = ("x.i_d", "x.i_q", "x.omega", "x.theta")
RAW_VOLTS = ("v_alpha", "v_beta")


def raw_records(c: dict, xa: np.ndarray, iq_a: np.ndarray, vab: np.ndarray, t_load) -> dict[str, np.ndarray]:
    """A firmware loop's records as one mapping (the codes ``c``, the plant states ``xa``
    (n, batch, 4), the active iq_ref ``iq_a``, the applied voltages ``vab`` (n, batch, 2) and
    the load torques ``t_load`` (n, batch)): what :func:`si_signals` reads."""
    return {
        **c,
        **{k: xa[:, :, i] for i, k in enumerate(RAW_PLANT)},
        "iq_active": iq_a,
        **{k: vab[:, :, i] for i, k in enumerate(RAW_VOLTS)},
        "t_load": t_load,
    }


def firmware_si(
    params: Params, pp: PlantParams, controller: str, c: dict, xa: np.ndarray, iq_a: np.ndarray, vab, t_load
) -> dict[str, np.ndarray]:
    """The float reference's signals (sim.SIGNALS but ``sigma``, SI units, (n, batch)) of a
    firmware loop's codes ``c``, plant states ``xa``, active iq_ref ``iq_a``, applied voltages
    ``vab`` and load torques ``t_load`` (n, batch)."""
    return si_signals(params, pp, controller, raw_records(c, xa, iq_a, vab, t_load))


def si_signals(
    params: Params, pp: PlantParams, controller: str, raw, names: Collection[str] | None = None
) -> dict[str, np.ndarray]:
    """:func:`firmware_si` of the records ``raw`` (:func:`raw_records`), only the signals
    ``names`` (None: all), each formed in one vectorised pass over the whole run."""
    d, sig = params.derived, params.signals
    w_fmt, iq_fmt, v_fmt = sig["omega"].fmt, sig["iq_ref"].fmt, sig["v_dq"].fmt
    w_rpm = d.w_base_rad_s / RPM

    def applied(r):  # the float loop's frame: the rotor at the period's start
        # (batch, n) blocks: the compiled loop's records as they are, a copy of the numpy loop's
        c = [np.ascontiguousarray(x.T) for x in (r["v_alpha"], r["v_beta"], pp.pole_pairs * r["x.theta"])]
        return tuple(v.T for v in dq_of(*c))

    s1 = CONTROLLER_STATE[controller] + ".s1"
    formulas: list[tuple[tuple[str, ...], Callable[[Any], tuple]]] = [
        (("w_ref",), lambda r: (to_real(r["dsp.omega_ref"], w_fmt) * w_rpm,)),
        (("omega",), lambda r: (r["x.omega"] / RPM,)),
        (("omega_meas",), lambda r: (to_real(r["dsp.omega"], w_fmt) * w_rpm,)),
        (("iq_ref",), lambda r: (to_real(r["iq_active"], iq_fmt) * d.i_base_a,)),
        (("i_d",), lambda r: (r["x.i_d"],)),
        (("i_q",), lambda r: (r["x.i_q"],)),
        (("v_d",), lambda r: (to_real(r["fpga.v_d"], v_fmt) * d.v_base_v,)),
        (("v_q",), lambda r: (to_real(r["fpga.v_q"], v_fmt) * d.v_base_v,)),
        (("t_load",), lambda r: (np.array(r["t_load"]),)),  # (a broadcast view in the records)
        (
            ("t_e",),
            lambda r: (pp.pole_pairs * (pp.psi_f_wb * r["x.i_q"] + (pp.ld_h - pp.lq_h) * r["x.i_d"] * r["x.i_q"]),),
        ),
        (("theta",), lambda r: (np.degrees(r["x.theta"]),)),
        (("e",), lambda r: (to_real(r["dsp.omega_ref"] - r["dsp.omega"], w_fmt) * w_rpm,)),
        (("s1",), lambda r: (to_real(r["dsp." + s1], sig["integrator"].fmt) * d.i_base_a * d.g,)),
        (("eso_z1",), lambda r: (to_real(r["dsp.eso.z1"], sig["eso_z1"].fmt) * w_rpm,)),
        (("eso_z2",), lambda r: (to_real(r["dsp.eso.z2"], sig["eso_z2"].fmt) * d.w_base_rad_s / d.ts_velocity_s,)),
        (("v_d_applied", "v_q_applied"), applied),
    ]
    out: dict[str, np.ndarray] = {}
    for group, f in formulas:
        if names is None or any(n in names for n in group):
            out.update(zip(group, f(raw)))
    return out if names is None else {k: v for k, v in out.items() if k in names}


class _Reads(dict):
    """A stand-in for a run's records that notes the keys read (one 1 x 1 record each)."""

    def __init__(self) -> None:
        super().__init__()
        self.read: set[str] = set()

    def __getitem__(self, key: str) -> np.ndarray:
        self.read.add(key)
        return np.zeros((1, 1))


def code_names(params: Params) -> list[str]:
    """The code signals of a firmware trace, in its order: the sensors, the FPGA top's outputs
    and state words, the DSP's loop-state words."""
    from firmware_model.sim.firmware import loop_state_names

    top = fpga_top(params)
    return [
        "adc_a",
        "adc_b",
        "enc_count",
        *(f"fpga.{p}" for p, _ in top.OUTPUTS),
        *(f"fpga.{n}" for n in top.state_words(top.reset(1))),
        *(f"dsp.{n}" for n in loop_state_names(params)),
    ]


def check_signals(names: Collection[str], params: Params) -> None:
    """ValueError unless every one of ``names`` is a signal of a firmware trace of ``params``."""
    if isinstance(names, str) or not names:
        raise ValueError("signals: a non-empty list of signal names expected")
    known = set(code_names(params)) | set(sim.SIGNALS) - {"sigma"}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"signals: no {', '.join(map(repr, unknown))} in a firmware trace")


def records_for(params: Params, pp: PlantParams, controller: str, names: Collection[str]) -> set[str]:
    """The records (:func:`raw_records`' keys) a trace of the signals ``names`` needs: the
    code signals among them and what their SI formulas read (found by forming them once on
    1 x 1 stand-ins, so the formulas are the one statement of it)."""
    reads = _Reads()
    si_signals(params, pp, controller, reads, names)
    return reads.read | (set(names) & set(code_names(params)))


def drive(loop: Generator[dict, tuple[dict, dict], Trace], fpga, batch: int) -> Trace:
    """Run ``loop`` with the FPGA as the bit-true model."""
    state = fpga.reset(batch)
    names = [p for p, _ in fpga.OUTPUTS]
    inputs = next(loop)
    while True:
        res = fpga.step(state, *(inputs[p] for p, _ in fpga.INPUTS))
        try:
            inputs = loop.send((dict(zip(names, res)), fpga.state_words(state)))
        except StopIteration as stop:
            return stop.value


def run(
    spec: Spec,
    scenario: Scenario,
    controller: str | None = None,
    mode: str = "fixed",
    params: Params | None = None,
    batch: int = 1,
    dsp: str | None = None,
    first: int = 0,
    engine: str = "compiled",
    signals: Collection[str] | None = None,
    **float_kw,
) -> Trace:
    """``scenario`` in ``mode`` (MODES); ``dsp`` picks the DSP of a cosim
    run ("model" or "c"; fixed is always the model, sil always C); ``first``: the batch is
    drives ``first ..`` of a larger one; ``engine`` (ENGINES) runs the bit-true models of
    fixed and sil; ``signals``: a fixed or sil trace of these signals only (what a caller
    reads: the compiled loop then records only what they need; None: every signal)."""
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r} (known: {', '.join(ENGINES)})")
    controller = controller or scenario.controller
    if mode == "float":
        return sim.run_float(spec, scenario, controller, batch=batch, first=first, **float_kw)
    if mode not in MODES:
        raise ValueError(f"mode {mode!r} (known: {', '.join(MODES)})")
    params = params or accept(spec)
    if mode == "cosim":
        from firmware_model.sim.cosim_ghdl import run_cosim

        return run_cosim(spec, [(scenario, controller)], params, dsp or "model")[0]
    if signals is not None:
        check_signals(signals, params)
    impl = "model" if mode == "fixed" else "c"
    t0 = time.perf_counter()
    if engine == "compiled":  # the whole loop as one kernel (sim.compiled_loop)
        tr = compiled_run(spec, scenario, controller, params, impl, batch, first, signals)
    else:  # the models as written, stepped from Python: the reference
        dsp_ = make_dsp(impl, params, batch, "numpy")
        loop = firmware_loop(spec, scenario, controller, dsp_, params, batch, first, signals)
        tr = drive(loop, fpga_top(params), batch)
    tr.meta.update(mode=mode, dsp=impl, fpga="model", engine=engine, wall_s=time.perf_counter() - t0)
    return tr
