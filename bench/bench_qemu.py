"""The qemu-m3 board's figures: image sizes and the DSP budget on target code (instructions per
``mc_fw_control_step`` of each controller under QEMU ``-icount shift=0``, -O2 and -Os), and over
its RS485 socket the identify round trip (median, p99) and the capture read-out (4 channels x
4000 samples = 64 kB) against the line rate of 921 600 baud (92 160 B/s), on an idle host and
with ``--load`` busy processes beside it.

    python bench/bench_qemu.py [--n 300] [--load 2]

QEMU's CMSDK UART model has no line timing (it moves a byte per pass of QEMU's main loop), so
the fraction of 921 600 baud is what the emulation reaches, not a wire limit.  The N-axis
budget: the firmware built for 1 and 6 axes of the paper's drive (mc_axes.h rendered into the
build cache), a 0.25-turn position step on every axis (the position PI runs every second
period, on all axes at once: max is that period), against the 150 MHz C28x's 15 000 cycles per
10 kHz period (M3 instructions are not C28x cycles: a scale).  Instruction counts do not depend on the host;
the round trip and throughput do (the machines are shared: read them within one run).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from bench_hil import measure  # the same measurement as the host-built board's figures

from firmware_model.build import load_params
from hil import qemu_m3
from hil.host import Board
from hil.transport import open_transport

LINE_BYTES_S = 921_600 / 10  # 8N1


def link_figures(b: qemu_m3.Build, n: int, params) -> dict:
    with tempfile.TemporaryDirectory() as d, qemu_m3.QemuBoard(b, Path(d) / "flash.bin") as q:
        with Board(open_transport(f"rs485:{q.url}"), timeout=0.5) as h:
            return measure(h, n, params)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--load", type=int, default=2, help="busy processes for the loaded run (0: none)")
    a = ap.parse_args()
    params = load_params(None)
    print("image sizes (arm-none-eabi-gcc, -mcpu=cortex-m3):")
    for opt in qemu_m3.OPTS:
        b = qemu_m3.build(params, opt)
        app, boot = qemu_m3.sizes(b.app_elf), qemu_m3.sizes(b.boot_elf)
        print(
            f"  {opt}: application text {app['text']} B, bss {app['bss']} B (capture ring "
            f"{16384 * 4} B); boot stage text {boot['text']} B"
        )
    print("instructions per mc_fw_control_step (1000 rpm velocity step, 2000 periods; mean [min, max], +-40):")
    for opt in qemu_m3.OPTS:
        counts = qemu_m3.count_instructions(params, opt)
        print("  " + opt + ": " + ", ".join(f"{c} {m:.0f} [{lo}, {hi}]" for c, (m, lo, hi) in counts.items()))
    from firmware_model.build.axes import replicated

    cycles = 150_000_000 // 10_000
    print(
        f"N-axis budget: instructions per mc_fw_control_step of N axes (position step; mean [min, max]; "
        f"share of the C28x's {cycles} cycles per period):"
    )
    for opt in qemu_m3.OPTS:
        for n in (1, 6):
            counts = qemu_m3.count_instructions(params, opt, axes=replicated(None, n), turns=0.25)
            print(
                f"  {opt} {n} {'axes' if n > 1 else 'axis'}: "
                + ", ".join(
                    f"{c} {m:.0f} [{lo}, {hi}] ({m / cycles:.1%}, max {hi / cycles:.1%})"
                    for c, (m, lo, hi) in counts.items()
                )
            )
    b = qemu_m3.build(params)
    rows = [("idle host", link_figures(b, a.n, params))]
    if a.load:
        burn = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.load)]
        try:
            rows.append((f"{a.load} busy processes", link_figures(b, a.n, params)))
        finally:
            for p in burn:
                p.kill()
                p.wait()
    print("RS485 over QEMU's socket (pyserial socket://):")
    for name, r in rows:
        frac = r["readout_kB_s"] * 1e3 / LINE_BYTES_S
        print(
            f"  {name:20s} identify median {r['rtt_med_ms']:.2f} ms, p99 {r['rtt_p99_ms']:.2f} ms; "
            f"read-out {r['bytes']} B at {r['readout_kB_s']:.1f} kB/s = {frac:.2f} of 921600 baud; "
            f"retries {r['retries']}"
        )


if __name__ == "__main__":
    main()
