"""HIL link figures against the emulated board: request round trip (identify, median and
p99 over N) and capture read-out throughput (4 channels x 4000 samples = 64 kB), for RS485
over a pty pair, CAN over python-can ``virtual`` (board in a thread of this process) and
CAN over ``udp_multicast`` (board in its own process; needs msgpack).

    python bench/bench_hil.py [--n 300] [--line-bps 0]

The machines are shared: read ratios within one run.  A pty has no line rate:
``--line-bps`` emulates one for the board's answers (e.g. 1000000 for 1 Mbaud RS485).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

from firmware_model.build import load_params
from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink
from hil.host import Board
from hil.transport import open_transport, udp_multicast_available


def measure(host: Board, n: int, params) -> dict:
    rtt = []
    for _ in range(n):
        host.identify()
        rtt.append(host.last_rtt_s)
    host.arm(["theta", "omega", "iq_ref", "sat"], trigger="omega", edge="immediate", length=4000)
    st = host.wait_capture(10)
    t0 = time.perf_counter()
    cap = host.read_capture(st)
    dt = time.perf_counter() - t0
    rtt.sort()
    return {
        "rtt_med_ms": statistics.median(rtt) * 1e3,
        "rtt_p99_ms": rtt[int(0.99 * (len(rtt) - 1))] * 1e3,
        "readout_kB_s": cap.words.nbytes / dt / 1e3,
        "bytes": cap.words.nbytes,
        "retries": host.stats["retries"],
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--line-bps", type=int, default=0)
    a = ap.parse_args()
    params = load_params(None)
    rows = []
    board = EmulatedBoard(params)
    link, path = PtyLink.open_pty(line_bps=a.line_bps)
    with BoardThread(board, [link]), Board(open_transport(f"rs485:{path}")) as h:
        rows.append(("rs485 pty" + (f" @{a.line_bps} bit/s" if a.line_bps else ""), measure(h, a.n, params)))
    board = EmulatedBoard(params)
    with BoardThread(board, [CanLink("virtual", "bench")]), Board(open_transport("can:virtual:bench")) as h:
        rows.append(("can virtual (thread)", measure(h, a.n, params)))
    if udp_multicast_available():
        chan = f"239.74.163.{os.getpid() % 200 + 10}"
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "firmware_model.cli.hilkit",
                "board",
                "emulate",
                "--can",
                f"udp_multicast:{chan}",
                "--frame-gap-us",
                "20",
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            proc.stdout.readline()
            with Board(open_transport(f"can:udp_multicast:{chan}"), timeout=0.5) as h:
                rows.append(("can udp_multicast (process)", measure(h, a.n, params)))
        finally:
            proc.terminate()
            proc.wait(5)
    print(f"{'link':32s} {'rtt median':>11s} {'rtt p99':>9s} {'read-out':>11s} {'retries':>8s}")
    for name, r in rows:
        print(
            f"{name:32s} {r['rtt_med_ms']:8.3f} ms {r['rtt_p99_ms']:6.3f} ms {r['readout_kB_s']:7.0f} kB/s "
            f"{r['retries']:8d}"
        )


if __name__ == "__main__":
    main()
