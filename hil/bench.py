"""``hilkit board run BENCH.toml``: one bench run, flash to report, from a bench file
(:mod:`hil.bench_file`: its schema and checks).

The run: open the link (every byte or frame logged, :mod:`hil.logged`) -> identify -> flash the
image unless the board already runs it or has it committed -> write and read back the spec's
parameter set (refused on a build-hash mismatch) -> park the rotor (hold 0 rpm, stop) -> arm a
capture triggered by the step -> start the step -> read the capture out -> simulate the same step
with the bit-true model (:func:`firmware_model.fixed_loop.run_fixed`, ideal current loop) ->
:func:`firmware_model.compare.compare` (model = A, board = B) and its report -> limits.

Exit codes: 0 every limit holds; 1 a limit (or the parameter check) failed; 2 bad bench file
(``hilkit: bench error: FILE: KEY: reason``, found before anything is written or the board is asked
to change anything -- at most identify and status were read); 3 link or board error (the board
may have acted; the output so far is kept in ``OUT.partial``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bench_file import MODEL_NAMES, Bench, BenchError, check_board, target_code
from .host import BoardTimeout
from .logged import ByteLog, LoggedCanTransport, LoggedRs485Transport

# --- the run -------------------------------------------------------------------------------

@dataclass
class Check:
    name: str
    value: object
    limit: object
    ok: bool
    unit: str = ""

    def line(self) -> str:
        v = f"{self.value:.4g}" if isinstance(self.value, float) else str(self.value)
        lim = f"<= {self.limit:g}" if isinstance(self.limit, (int, float)) and not isinstance(self.limit, bool) \
            else f"== {self.limit}"
        return f"  {'PASS' if self.ok else 'FAIL'}  {self.name:20s} {v:>10s} {self.unit:4s} (limit {lim})"


def step_response(t: np.ndarray, y: np.ndarray, target: float, band_pct: float) -> tuple[float, float | None]:
    """(overshoot in % of |target|, settling time in s: from t = 0 into +-band_pct of the target for
    good; None when the capture ends outside the band).  Samples at t >= 0 only."""
    s = t >= 0
    t, y = t[s], y[s] * math.copysign(1.0, target)
    a = abs(target)
    over = max(0.0, float(np.max(y)) - a) / a * 100.0
    out = np.flatnonzero(np.abs(y - a) > band_pct / 100.0 * a)
    if out.size == 0:
        return over, 0.0
    if out[-1] == len(y) - 1:
        return over, None
    return over, float(t[out[-1] + 1])


def board_compare_trace(tr, bench: Bench, theta0_turns: float = 0.0):
    """The board trace in the model's names and units (omega_ref -> w_ref; theta in degrees
    relative to where the step started)."""
    from firmware_model.trace import Trace

    sig, units = {}, {}
    for c, m in MODEL_NAMES.items():
        if c in tr:
            v = np.asarray(tr[c], float)
            if c == "theta":
                v, units[m] = (v - theta0_turns) * 360.0, "deg"
            else:
                units[m] = tr.units[c]
            sig[m] = v
    return Trace(tr.t, sig, units, {**tr.meta, "source": "hil board (bench run)"})


def model_trace(bench: Bench, target_code: int):
    """The same step in :func:`firmware_model.fixed_loop.run_fixed` (bit-true controller, ideal
    current loop, rigid rotor), from rest, the step at t = 0 with the board's quantised target."""
    from firmware_model.fixed_loop import run_fixed
    from firmware_model.scenario import Profile, Scenario

    p = bench.params
    if bench.mode == "velocity":
        ref = target_code * 2.0 ** -p.signals["omega"].fmt.f * p.spec["base"]["speed_rpm"]  # rpm
    else:
        ref = target_code * 2.0 ** -p.signals["position"].fmt.f * 360.0  # degrees
    empty = Profile(np.zeros(0), np.zeros(0), "step")
    n = bench.post * bench.decimation
    sc = Scenario(name=f"bench {bench.name}", path=str(bench.path), duration_s=n / bench.sample_hz,
                  controller=bench.controller, kind=bench.mode, reference=Profile(np.array([0.0]), np.array([ref]), "step"),
                  load=empty, noise_std_rpm=0.0, noise_bandwidth_hz=1000.0, noise_seed=1, rs_scale=1.0, j_scale=1.0,
                  b_scale=1.0)
    tr = run_fixed(p.spec, sc, bench.controller, current="ideal", params=p)
    tr.meta.update({"source": "model: firmware_model.fixed_loop.run_fixed (ideal current loop)"})
    return tr


class _Progress:
    def __init__(self, n: int, quiet: bool):
        self.k, self.n, self.quiet = 0, n, quiet
        self.t0 = time.monotonic()

    def step(self, text: str) -> None:
        self.k += 1
        self.say(f"[{self.k}/{self.n}] {text}")

    def say(self, text: str) -> None:
        if not self.quiet:
            print(f"{time.monotonic() - self.t0:7.2f} s  {text}", flush=True)


def _park(h, bench: Bench, timeout_s: float = 10.0) -> float:
    """Hold 0 rpm until the rotor rests (|omega| < 0.5 rpm, five polls in a row), then stop:
    the model starts from rest, and the trigger needs omega_ref = 0 before the step.  Returns
    the last |omega| in rpm."""
    h.start("velocity", 0, bench.controller)
    base = bench.params.spec["base"]["speed_rpm"] * 2.0 ** -bench.params.signals["omega"].fmt.f
    deadline, calm, w = time.monotonic() + timeout_s, 0, math.inf
    while time.monotonic() < deadline and calm < 5:
        w = abs(h.status()["omega"]) * base
        calm = calm + 1 if w < 0.5 else 0
        time.sleep(0.005)
    h.stop()
    return w


def _wait_board_time(h, seconds: float, timeout_s: float = 10.0) -> None:
    """Wait until ``seconds`` of the board's own time have passed (its clock, not ours: an
    emulated board may run slower than wall time)."""
    t_end = h.status()["t_us"] + seconds * 1e6
    deadline = time.monotonic() + timeout_s
    while h.status()["t_us"] < t_end:
        if time.monotonic() > deadline:
            raise BoardTimeout(f"the board's clock did not advance {seconds:g} s in {timeout_s:g} s")
        time.sleep(min(0.005, seconds / 4))


def run(bench: Bench, quiet: bool = False, force_flash: bool = False) -> int:
    """Run ``bench`` (see the module doc); returns the exit code.  Link and board errors raise
    (:class:`~hil.host.BoardTimeout`, :class:`~hil.host.BoardError`, :class:`~hil.transport.TransportError`,
    :class:`~hil.flash.FlashError`) after the partial output was kept in ``OUT.partial``."""
    import can

    from firmware_model.compare import compare, write_report

    from . import flash as F
    from .host import Board, BoardError, HashMismatch, capture_to_trace

    prog = _Progress(6, quiet)
    # the run writes into a hidden staging folder beside OUT: a refusal (even one found after
    # identify) leaves the tree as it was, a link or board error keeps it as OUT.partial, a
    # finished run becomes OUT
    made = _first_missing(bench.out.absolute().parent)
    bench.out.absolute().parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{bench.out.name}.", suffix=".running", dir=bench.out.absolute().parent))
    params = bench.params
    summary: dict = {"bench": str(bench.path), "name": bench.name, "link": bench.link, "node": bench.node,
                     "mode": bench.mode, "target": bench.target, "controller": bench.controller,
                     "spec_hash32": f"{params.spec_hash32:#010x}", "build_hash32": f"{params.build_hash32:#010x}"}
    checks: list[Check] = []
    kind = bench.link.partition(":")[0]
    chan = bench.link.partition(":")[2]
    logger = bytelog = None
    try:
        if kind == "can":
            logger = can.Logger(str(tmp / f"bus-can.{bench.bus_log}"))
            t = LoggedCanTransport(chan, logger, node=bench.node)
            summary["bus_log"] = f"bus-can.{bench.bus_log}"
        else:
            bytelog = ByteLog(tmp / "bus-rs485.log", bench.link)
            t = LoggedRs485Transport(chan, bytelog, baudrate=bench.baudrate, rs485=bench.rs485_mode)
            summary["bus_log"] = "bus-rs485.log"
    except BaseException:  # the link did not open: nothing to keep
        for lg in (logger, bytelog):
            if lg is not None:
                (lg.stop if lg is logger else lg.close)()
        _discard(tmp, made)
        raise
    h = Board(t, node=bench.node, timeout=bench.timeout_s, retries=bench.retries)
    failed_early = None
    try:
        ident = h.identify()
        # what only the board can refuse, before it is asked to change anything (identify and
        # status only read)
        check_board(bench, ident, h.status()["theta"] if bench.mode == "position" else None)
        prog.step(f"{bench.link} node {bench.node}: firmware {ident['fw_major']}.{ident['fw_minor']}."
                  f"{ident['fw_patch']}, spec hash {ident['spec_hash32']:#010x}, "
                  f"build hash {ident['build_hash32']:#010x} "
                  f"(round trip {h.last_rtt_s * 1e3:.2f} ms)")
        summary["identify"] = ident
        # --- image
        summary["flash"] = _flash(h, bench, force_flash, prog, F)
        # --- parameters
        if bench.params_write:
            try:
                n = h.write_param_set(params)
                prog.step(f"wrote {n} parameters (build hash {params.build_hash32:#010x})")
            except HashMismatch as e:
                prog.step(f"parameter write refused: {e}")
                failed_early = f"parameters: {e}"
        else:
            prog.step("parameters: check only (params.write = false)")
        if failed_early is None:
            hsh, codes = h.read_params()
            want = [c.code for c in params.coefs.values()]
            bad = [c.name for c, code in zip(params.coefs.values(), codes) if code != c.code]
            same = hsh == params.build_hash32 and codes == want
            summary["params"] = {"board_hash": f"{hsh:#010x}", "equal": same, "different": bad}
            prog.say(f"  read back: board build hash {hsh:#010x}, {'equal' if same else f'DIFFERENT: {bad}'}")
            if not same:
                failed_early = f"parameters differ from the spec's ({len(bad)} codes, hash {hsh:#010x})"
        if failed_early:
            checks.append(Check("parameters", False, True, False))
            return _finish(bench, tmp, summary, checks, prog, t, logger, bytelog, h, failed_early)
        # --- motion and capture
        length = bench.pre + bench.post  # fits the board's ring: check_board
        w_rest = _park(h, bench)
        theta0 = h.status()["theta"]
        code = target_code(params, bench.mode, bench.target)
        if bench.mode == "position":
            code += theta0  # relative to where the rotor rests
        sign = 1 if bench.target > 0 else -1
        level = code // 2 if bench.mode == "velocity" else sign  # omega_ref: half the step, or its first code
        n = h.arm(bench.channels, trigger="omega_ref", level_code=level, edge="rising" if sign > 0 else "falling",
                  pre_trigger=bench.pre, length=length, decimation=bench.decimation)
        history_s = (bench.pre + 2) * bench.decimation / bench.sample_hz  # the pre-trigger history
        _wait_board_time(h, history_s, timeout_s=10.0 + 2.0 * history_s)
        h.start(bench.mode, code, bench.controller)
        prog.step(f"{bench.mode} step to {bench.target:g} {'rpm' if bench.mode == 'velocity' else 'turn'} "
                  f"({bench.controller}, rotor at rest: {w_rest:.2g} rpm); capture {n} samples x "
                  f"{len(bench.channels)} channels ({', '.join(bench.channels)})")
        complete, cap, why = False, None, ""
        try:
            st = h.wait_capture(bench.wait_s)
            t0 = time.monotonic()
            cap = h.read_capture(st)
            dt = time.monotonic() - t0
            complete = cap.words.shape == (length, len(bench.channels))
            why = "" if complete else f"{cap.words.shape[0]} of {length} samples"
            prog.say(f"  read out {st['n_bytes']} bytes in {dt:.3f} s, CRC-32 {cap.crc32:#010x} ok")
        except (BoardError, BoardTimeout) as e:
            why = str(e)
            prog.say(f"  read-out failed: {e}")
        finally:
            h.stop()
        summary["readout"] = {"complete": complete, "reason": why}
        if bench.limits.get("readout_complete", True) or not complete:
            checks.append(Check("readout_complete", complete, True, complete))
        if cap is None:
            return _finish(bench, tmp, summary, checks, prog, t, logger, bytelog, h, f"capture: {why}")
        tr = capture_to_trace(cap, params, {"link": bench.link, "bench": str(bench.path), "mode": bench.mode,
                                            "controller": bench.controller, "target_code": code})
        k_step = int(np.flatnonzero(np.asarray(tr["omega_ref"]) != 0)[0]) if np.any(tr["omega_ref"] != 0) else -1
        if k_step != bench.pre:  # the step sample is t = 0 on both traces
            prog.say(f"  note: the step is at sample {k_step}, not the trigger sample {bench.pre}")
            if k_step >= 0:
                tr.t = tr.t - tr.t[k_step]
        tr.save(tmp / "board.npz")
        tr.save(tmp / "board.csv")
        # --- model and comparison
        m = model_trace(bench, code - (theta0 if bench.mode == "position" else 0))
        m.save(tmp / "model.npz")
        m.save(tmp / "model.csv")
        theta0_turns = theta0 * 2.0 ** -params.signals["position"].fmt.f
        b = board_compare_trace(tr, bench, theta0_turns)
        r = compare(m, b, signals=bench.compare_signals, delay=bench.delay)
        r.a_path, r.b_path = "model.npz", "board.npz"
        write_report(r, tmp, "model (run_fixed, ideal current loop)", "board")
        mt = r.metrics
        summary["compare"] = {n: {"max_abs_err": x.max_abs_err, "rms_err": x.rms_err, "unit": x.unit,
                                  "t_max_err_s": x.t_max_err} for n, x in mt.items()}
        summary["compare_delay_s"] = r.delay_s
        prog.step("model: fixed_loop.run_fixed, ideal current loop; compare: " + ", ".join(
            f"{n} max {x.max_abs_err:.4g} {x.unit} (rms {x.rms_err:.3g})" for n, x in mt.items()))
        # --- limits
        if bench.mode == "velocity":
            y, target = np.asarray(b["omega"]), bench.target
        else:
            y, target = np.asarray(b["theta"]) / 360.0, (code - theta0) * 2.0 ** -params.signals["position"].fmt.f
        over, settle = step_response(b.t, y, target, bench.settling_band_pct)
        m_over, m_settle = step_response(m.t, np.asarray(m["omega"] if bench.mode == "velocity" else m["theta"] / 360.0),
                                         target, bench.settling_band_pct)
        summary["response"] = {"board": {"overshoot_pct": over, "settling_s": settle},
                               "model": {"overshoot_pct": m_over, "settling_s": m_settle},
                               "settling_band_pct": bench.settling_band_pct}
        lim = bench.limits
        for k, val, unit in (("omega_err_max_rpm", mt.get("omega") and mt["omega"].max_abs_err, "rpm"),
                             ("omega_err_rms_rpm", mt.get("omega") and mt["omega"].rms_err, "rpm"),
                             ("iq_err_max_a", mt.get("iq_ref") and mt["iq_ref"].max_abs_err, "A"),
                             ("overshoot_pct_max", over, "%"),
                             ("settling_ms_max", None if settle is None else settle * 1e3, "ms")):
            if k in lim:
                checks.append(Check(k, math.inf if val is None else float(val), lim[k],
                                    val is not None and val <= lim[k], unit))
        return _finish(bench, tmp, summary, checks, prog, t, logger, bytelog, h, None)
    except BaseException as e:
        _close(t, logger, bytelog)
        if isinstance(e, BenchError):  # refused after identify, before the board acted: nothing kept
            _discard(tmp, made)
        elif tmp.exists():  # the board may have acted: keep what there is
            _keep(tmp, bench.out.with_name(bench.out.name + ".partial"))
        raise


def _flash(h, bench: Bench, force: bool, prog: _Progress, F) -> dict:
    """Flash ``bench.image`` unless the board runs it, or has it committed; then (``reset``,
    the default) restart the board into it and check that it runs it."""
    img = bench.image
    if img is None:
        prog.step("image: none in the bench file, not flashed")
        return {"skipped": True, "reason": "no [image]"}
    force = force or bench.image_force
    if F.vendor_section(bench.flash, img.target):
        cmd = F.vendor_flash(bench.flash, img)
        prog.step(f"flashed {img} with {' '.join(cmd)}")
        return {"skipped": False, "tool": cmd}
    if not force:
        st = h.request("flash_status")
        if st["state"] == 3 and (st["crc32"], st["length"], st["version"]) == (img.crc32, img.length, img.version):
            note = (f"board has {img.version_str} (CRC-32 {img.crc32:#010x}) committed in bank "
                    f"{'AB'[st['bank']]}, runs after the next reset: not flashed again")
            prog.step(f"image: {note}")
            return {"skipped": True, "reason": note, **_reset_into(h, bench, img, prog, F)}
    last = [0.0]

    def progress(done, total):
        now = time.monotonic()
        if not prog.quiet and (done == total or now - last[0] > 0.5):
            last[0] = now
            print(f"\r  {done}/{total} blocks ({100 * done / max(total, 1):5.1f} %)", end="" if done < total else "\n",
                  file=sys.stderr, flush=True)

    r = F.flash_with_resume(h, img, progress=progress, skip_same=not force)
    if r.skipped:
        prog.step(f"image: {r.notes[-1]}")
        return {"skipped": True, "reason": r.notes[-1]}
    prog.step(f"flashed {img} to bank {'AB'[r.bank]}: {r.blocks_sent}/{r.blocks_total} blocks in {r.seconds:.2f} s; "
              f"committed (record seq {r.seq}), runs after the next reset")
    return {"skipped": False, "bank": r.bank, "seq": r.seq, "blocks_sent": r.blocks_sent, "seconds": r.seconds,
            "notes": r.notes, **_reset_into(h, bench, img, prog, F)}


def _reset_into(h, bench: Bench, img, prog: _Progress, F) -> dict:
    """Restart the board into the committed ``img`` (``[image] reset``); a board that comes
    back running another image is a :class:`~hil.flash.FlashError`."""
    if not bench.image_reset:
        return {"reset": False}
    ident = h.reset()
    if ident["image_crc32"] != img.crc32:
        raise F.FlashError(f"after its reset the board runs the image of CRC-32 {ident['image_crc32']:#010x}, "
                           f"not the flashed {img.version_str} ({img.crc32:#010x})")
    try:  # the image now running was checked against the one before it: its sizes may differ
        check_board(bench, ident)
    except BenchError as e:
        raise F.FlashError(f"the board was flashed and reset, and the image it now runs does not fit the bench "
                           f"file: {e.key}: {e.reason}") from None
    prog.step(f"reset: the board runs {img.version_str} from bank {'AB'[ident['image_bank']]}")
    return {"reset": True, "running_bank": ident["image_bank"]}


def _first_missing(d: Path) -> Path | None:
    """The outermost folder of ``d`` (``d`` included) that does not exist yet, or None."""
    first = None
    while not d.exists():
        first, d = d, d.parent
    return first


def _discard(tmp: Path, made: Path | None) -> None:
    """Remove the staging folder and the folders the run made for it: as if it never ran."""
    shutil.rmtree(tmp, ignore_errors=True)
    d = tmp.parent
    while made is not None and d != made.parent:
        try:
            d.rmdir()  # only if empty: something else may have put files there meanwhile
        except OSError:
            break
        d = d.parent


def _keep(tmp: Path, dest: Path) -> None:
    """The staging folder becomes ``dest`` (a finished run's OUT, or OUT.partial), replacing it."""
    if dest.exists():
        shutil.rmtree(dest)
    tmp.rename(dest)


def _close(t, logger, bytelog) -> None:
    t.close()
    if logger is not None:
        logger.stop()
    if bytelog is not None:
        bytelog.close()


def _finish(bench: Bench, tmp: Path, summary: dict, checks: list[Check], prog: _Progress, t, logger, bytelog, h,
            error: str | None) -> int:
    """Board log, summary.json, the summary on stdout; the finished folder replaces ``bench.out``."""
    try:
        log = h.read_log()
        (tmp / "board-log.txt").write_text("".join(f"{e['seq']:6d} {e['t_us'] / 1e6:12.6f} s  {e['text']}\n"
                                                   for e in log), encoding="utf-8")
    except Exception as e:  # noqa: BLE001 -- the log is a convenience: its loss must not hide the result
        prog.say(f"  board log not read: {e}")
    summary["link_stats"] = {**h.stats, **t.stats}
    _close(t, logger, bytelog)
    ok = error is None and all(c.ok for c in checks)
    summary["checks"] = [dataclasses.asdict(c) for c in checks]
    summary["error"] = error
    summary["result"] = "pass" if ok else "fail"
    from firmware_model.compare import _jsonable

    (tmp / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n", encoding="utf-8")
    _keep(tmp, bench.out)
    stale = bench.out.with_name(bench.out.name + ".partial")  # an earlier failed run's
    if stale.exists():
        shutil.rmtree(stale)
    prog.step(f"wrote {bench.out}/: " + ", ".join(sorted(p.name for p in bench.out.iterdir()
                                                        if not p.name.endswith(".png"))) + ", *.png")
    print(f"bench {bench.name}: {'PASS' if ok else 'FAIL'}" + (f" ({error})" if error else ""))
    for c in checks:
        print(c.line())
    return 0 if ok else 1
