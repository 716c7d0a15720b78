"""Where the time of ``hilkit verify vhdl`` goes, per FPGA block.

    /work/venv/bin/python bench/bench_fpga_verify.py [--vectors 100000] [--max-clocks 1000000]
        [--blocks mc_park,mc_current_pi] [--backends llvm,mcode] [--profile] [--no-suite]

Per block, the same vector file (the model's, as ``verify vhdl`` writes it)
through:

* model:      the Python model making the expected codes (``run`` /
              ``run_sequences`` of the stimulus), vectors/s;
* harness:    ``verify vhdl``'s path: the generated bench under cocotb
              (``firmware_model/verify/harness.py`` waits for ``done``), one
              simulation on one core, per GHDL backend;
* standalone: the same bench with a wrapper top that raises ``start``, run by
              GHDL directly (no cocotb, no VPI), per backend; ``harness /
              standalone`` is the cocotb cost (its start-up, ~1 s a run);
* build:      analysis + elaboration of the harness bench (llvm);
* gen:        stimulus + model + writing the file.

``--profile`` samples the standalone llvm simulation with ``perf`` (dwarf
call graphs) and splits its time into the DUT's processes, the bench's
(the stream entity: file reading and scoreboard; the generated bench: the
integer <-> vector conversions of the ports) and GHDL's kernel (signal
updates, scheduling: the rest).

A block's vectors are capped at ``--max-clocks`` simulated clocks (the PI
and the top need ~60-70 clocks a vector; the table prints what ran).  The
suite line runs ``verify_vhdl`` on every block at ``--vectors`` (the top at
its default periods) on all cores and prints its wall time.  Simulations
here run one at a time, so the per-block figures are per core; two at once
on this 2-core VM run at ~0.65x each (measured: 6.9 s alone, 10.4 s + 10.8 s
side by side).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_model.verify import ghdl, vhdl  # noqa: E402


def wrapper_vhdl(block: str) -> str:
    """A top that starts tb_<block> and stops the simulation when it is done
    (the counters are reported by the stream entity itself)."""
    return f"""-- standalone run of tb_{block} without cocotb (bench/bench_fpga_verify.py)
library ieee;
use ieee.std_logic_1164.all;

entity sa_{block} is
  generic (vector_file_g : string := "vectors.txt"; latency_g : natural := 1;
           period_g : positive := 1; dead_g : natural := 0);
end entity sa_{block};

architecture sim of sa_{block} is
  signal start, done : std_logic := '0';
  signal errors, checked : std_logic_vector(31 downto 0);
begin
  start <= '1' after 1 ns;
  tb : entity work.tb_{block}
    generic map (vector_file_g => vector_file_g, latency_g => latency_g{", period_g => period_g, dead_g => dead_g" if block == "mc_pwm" else ""})
    port map (start => start, done => done, errors => errors, vectors_checked => checked);
  p_end : process
  begin
    wait until done = '1';
    assert errors = (errors'range => '0') report "sa_{block}: mismatches" severity failure;
    std.env.finish;
  end process p_end;
end architecture sim;
"""


def build_standalone(block: str, backend: str) -> tuple[Path, float]:
    wd = ghdl.build_root() / f"sa_{block}-{backend}"
    wd.mkdir(parents=True, exist_ok=True)
    top = wd / f"sa_{block}.vhd"
    top.write_text(wrapper_vhdl(block))
    srcs = [str(p) for p in ghdl.compile_order()] + [
        str(vhdl.STREAM_PKG),
        str(vhdl.STREAM_ENTITY),
        str(vhdl.write_bench(block)),
        str(top),
    ]
    binary = f"ghdl-{backend}"
    t0 = time.perf_counter()
    for cmd in (["-i", "--std=08", f"--workdir={wd}", *srcs], ["-m", "--std=08", f"--workdir={wd}", f"sa_{block}"]):
        subprocess.run([binary, *cmd], check=True, cwd=wd, capture_output=True, text=True)
    return wd, time.perf_counter() - t0


def standalone_cmd(block: str, backend: str, wd: Path, vec: Path, generics: dict) -> list[str]:
    gen = [f"-g{k}={v}" for k, v in {"vector_file_g": vec, **generics}.items()]
    return [f"ghdl-{backend}", "-r", "--std=08", f"--workdir={wd}", f"sa_{block}", *gen]


def run_standalone(cmd: list[str], wd: Path) -> float:
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=wd, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if p.returncode != 0 or " 0 mismatches" not in p.stdout + p.stderr:
        raise RuntimeError(f"standalone {' '.join(cmd)} failed:\n{(p.stdout + p.stderr)[-2000:]}")
    return dt


def profile(block: str, cmd: list[str], wd: Path) -> dict | None:
    """Shares of the standalone llvm run (perf, dwarf call graphs): DUT, bench
    reader/scoreboard, bench port conversions, kernel."""
    if not shutil.which("perf"):
        return None
    data = wd / "perf.data"
    exe = [str(wd / f"sa_{block}"), *cmd[5:]]  # the elaborated executable, same generics
    p = subprocess.run(
        ["perf", "record", "-q", "--call-graph", "dwarf", "-F", "400", "-o", str(data), *exe],
        cwd=wd,
        capture_output=True,
        text=True,
    )
    if p.returncode != 0:
        return None
    rep = subprocess.run(
        ["perf", "report", "-i", str(data), "--children", "--sort", "symbol", "-g", "none", "--stdio"],
        cwd=wd,
        capture_output=True,
        text=True,
    ).stdout
    share = {"dut": 0.0, "reader+scoreboard": 0.0, "port conversions": 0.0}
    # processes do not nest: their inclusive shares add up
    for m in re.finditer(r"^\s*([\d.]+)%\s+[\d.]+%\s+\[\.\]\s+work__(\w+?)__ARCH__\w*PROC\b", rep, re.M):
        pct, entity = float(m[1]), m[2]
        if entity == "tb_mc_stream":
            share["reader+scoreboard"] += pct
        elif entity.startswith("tb_") or entity.startswith("sa_"):
            share["port conversions"] += pct
        else:
            share["dut"] += pct
    share["kernel"] = max(0.0, 100.0 - sum(share.values()))
    data.unlink(missing_ok=True)
    return share


def model_rate(block: str, n: int) -> tuple[int, float]:
    """(vectors, seconds) of the model computing the expected codes."""
    m = vhdl._model(block)
    if block == "mc_pwm":
        from firmware_model.fpga.mc_pwm import mc_pwm

        pm = mc_pwm()
        cmp = pm.stimulus(np.random.default_rng(0), n)
        t0 = time.perf_counter()
        pm.run(cmp)
        return n, time.perf_counter() - t0
    if m.STATEFUL:
        seqs = m.sequences(n, 0)
        t0 = time.perf_counter()
        m.run_sequences(seqs)
        return int(next(iter(seqs.values())).size), time.perf_counter() - t0
    stim = m.stimulus(n, 0)
    t0 = time.perf_counter()
    m.run(stim)
    return len(next(iter(stim.values()))), time.perf_counter() - t0


def one_stream(block: str, n: int):
    """(generics, stream) of ~n vectors as verify writes them (one shard)."""
    m = vhdl._model(block)
    if block == "mc_pwm":
        # the spec's own period and dead time only: one simulation
        from firmware_model.fpga.mc_pwm import mc_pwm

        pm = mc_pwm(m.params)
        rng = np.random.default_rng(0)
        cmp = pm.stimulus(rng, n)
        reset, wait = np.zeros(n, np.int64), np.zeros(n, np.int64)
        reset[0], wait[-1] = vhdl.RESET_CYCLES, 2
        st = vhdl.Stream(np.ones(n, np.int64), {f"cmp_{p}": v for p, v in cmp.items()}, pm.run(cmp), reset, wait)
        return pm.vhdl_generics(), st
    (st,) = vhdl.stream_vectors(m, n, 0, 1)
    return (m.vhdl_generics() if hasattr(m, "vhdl_generics") else {}), st


def bench_block(block: str, n: int, backends: list[str], do_profile: bool) -> dict:
    m = vhdl._model(block)
    row = {"block": block}
    nm, tm = model_rate(block, n)
    row["model"] = nm / tm
    t0 = time.perf_counter()
    generics, st = one_stream(block, n)
    row["gen_s"] = time.perf_counter() - t0  # stimulus + model + file (below)
    row["clocks"] = vhdl._clocks(st)
    for be in backends:
        b = vhdl.build_bench(block, be)
        row[f"build_{be}"] = b.seconds
        path = b.build_dir / "bench" / "vectors.txt"
        t0 = time.perf_counter()
        count = vhdl.write_stream_file(path, m, st)
        row["gen_s"] += (time.perf_counter() - t0) / len(backends)
        row["vectors"] = count
        r = ghdl.run(b, vhdl.COCOTB_MODULE, **vhdl.stream_run_kwargs(m, "bench", path, count, generics=generics))
        ghdl.check([r])
        row[f"harness_{be}"] = count / r.seconds
        wd, _ = build_standalone(block, be)
        cmd = standalone_cmd(block, be, wd, path, {"latency_g": m.LATENCY, **generics})
        row[f"standalone_{be}"] = count / run_standalone(cmd, wd)
        if do_profile and be == "llvm":
            row["profile"] = profile(block, cmd, wd)
        path.unlink(missing_ok=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--vectors",
        type=lambda v: int(float(v)),
        default=100_000,
        help="vectors per block (suite; per block capped by --max-clocks)",
    )
    ap.add_argument(
        "--max-clocks",
        type=lambda v: int(float(v)),
        default=1_000_000,
        help="cap of the simulated clocks of one per-block measurement",
    )
    ap.add_argument("--blocks", default=None, help="comma-separated (default: all of verify vhdl)")
    ap.add_argument("--backends", default="llvm,mcode")
    ap.add_argument("--profile", action="store_true", help="perf split of the standalone llvm run")
    ap.add_argument("--no-suite", action="store_true", help="skip the whole-suite wall time")
    args = ap.parse_args(argv)
    vhdl.check_package_current()
    blocks = args.blocks.split(",") if args.blocks else vhdl.known_blocks()
    backends = [b for b in args.backends.split(",") if shutil.which(f"ghdl-{b}")]
    rows = []
    for blk in blocks:
        m = vhdl._model(blk)
        per_vec = vhdl._estimate_clocks(m, 1000) / 1000
        n = max(1000, min(args.vectors, int(args.max_clocks / per_vec)))
        rows.append(bench_block(blk, n, backends, args.profile))
        r = rows[-1]
        print(f"  {blk}: {r['vectors']} vectors, {r['clocks']} clocks", file=sys.stderr, flush=True)

    cols = ["model"] + [f"{k}_{b}" for b in backends for k in ("harness", "standalone")]
    print(
        "\nvectors/s per core (one simulation at a time); harness = verify's cocotb path, "
        "standalone = the same bench and file without cocotb; h/sa = harness time / standalone time"
    )
    head = f"{'block':16s} {'vectors':>8s} {'clk/vec':>7s} " + " ".join(f"{c:>17s}" for c in cols)
    head += "  " + " ".join(f"{'h/sa ' + b:>10s}" for b in backends) + f" {'build':>6s} {'gen':>5s}"
    print(head)
    for r in rows:
        line = f"{r['block']:16s} {r['vectors']:8d} {r['clocks'] / r['vectors']:7.1f} "
        line += " ".join(f"{r[c]:17.4g}" for c in cols)
        line += "  " + " ".join(f"{r[f'standalone_{b}'] / r[f'harness_{b}']:10.2f}" for b in backends)
        line += f" {r.get('build_llvm', 0):6.1f} {r['gen_s']:5.1f}"
        print(line)
    if args.profile:
        print("\nstandalone llvm simulation time (perf, % of samples):")
        print(f"{'block':16s} {'DUT':>6s} {'reader+scoreboard':>18s} {'port conv.':>10s} {'kernel':>7s}")
        for r in rows:
            p = r.get("profile")
            if p:
                print(
                    f"{r['block']:16s} {p['dut']:6.1f} {p['reader+scoreboard']:18.1f} "
                    f"{p['port conversions']:10.1f} {p['kernel']:7.1f}"
                )
    if not args.no_suite and not args.blocks:
        timing: dict = {}
        res = vhdl.verify_vhdl(None, args.vectors, timing=timing)
        bad = [r["block"] for r in res if not r["ok"]]
        print(
            f"\nsuite at --vectors {args.vectors} (top: {dict((r['block'], r['vectors']) for r in res)['mc_current_loop']}"
            f" periods), {ghdl.jobs()} cores: wall {timing['wall_s']:.1f} s, "
            f"{sum(r['sim_s'] for r in res):.0f} core-seconds of simulation; "
            f"{'all ok' if not bad else 'FAILED: ' + ', '.join(bad)}"
        )
        for r in res:
            print(
                f"  {r['block']:16s} {r['vectors']:8d} {r['unit']:8s} mismatches {r['mismatches']}  "
                f"build {r['build_s']:5.1f} s  gen {r['gen_s']:5.1f} s  sim {r['sim_s']:7.1f} core-s  "
                f"({r['sim_wall_s']:.0f} s wall, x{r['shards']})"
            )
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
