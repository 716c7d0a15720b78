"""XCP on SxI figures against the emulated board on a real pty (pyxcp's SxI transport through
pyserial, the frame of the A2L's XCP_ON_SxI): the SHORT_UPLOAD round trip, and DAQ of K int64
loop signals (DTO CTR + timestamp) at the velocity-loop event with the board's answers sent at
the line rate of 921 600 baud (the pty itself has none): samples received and lost per second,
the line's use (10 bits a byte, 8N1) as a fraction of its rate, and what 10 kHz would take.

    python bench/bench_xcp_sxi.py [--seconds 2] [--signals 1 3] [--prescaler 10]

The machines are shared: read ratios within one run.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path


def _board(line_bps: int):
    from firmware_model.build import load_params
    from firmware_model.sim.firmware import EPK_SYMBOL, board_image, board_symbol_address
    from hil import a2l
    from hil.emulator import EmulatedBoard, PtyLink

    params = load_params(None)
    elf = board_image(params)
    with tempfile.TemporaryDirectory() as tmp:
        a2l.write(params, Path(tmp) / "board.a2l", elf)
        text = (Path(tmp) / "board.a2l").read_text()
    board = EmulatedBoard(params, xcp_base=board_symbol_address(elf), xcp_epk=board_symbol_address(elf, EPK_SYMBOL))
    link, path = PtyLink.open_pty(line_bps=line_bps)
    return params, text, board, link, path


def round_trip(n: int = 500) -> float:
    """Median SHORT_UPLOAD (4 bytes) round trip in ms, the pty at its own speed."""
    from hil.emulator import BoardThread
    from hil.xcp_host import XcpBoard

    _, text, board, link, path = _board(0)
    with BoardThread(board, [link]), XcpBoard(f"rs485:{path}", text) as xb:
        dts = []
        for _ in range(n):
            t0 = time.perf_counter()
            xb.upload(xb.cal["pos_kp"].address, 4)
            dts.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(dts)


def daq(k: int, seconds: float, prescaler: int) -> dict:
    from firmware_model.sim.firmware import loop_state_names
    from hil import a2l, protocol, xcp_daq
    from hil.emulator import BoardThread
    from hil.xcp_host import DaqRecording, XcpBoard

    baud = protocol.PROTO.xcp["sxi_baudrate"]
    params, text, board, link, path = _board(baud)
    meas = a2l.measured(text)
    names = [n for n in loop_state_names(params) if meas[n].size == 8][:k]
    with BoardThread(board, [link]), XcpBoard(f"rs485:{path}", text) as xb:
        rec = DaqRecording(xb, names, prescaler)
        sent0, lost0 = board.xcp_daq_counts()
        k0 = board.k
        rec.start()
        t0 = time.monotonic()
        time.sleep(seconds)
        rec.stop()
        dt = time.monotonic() - t0
        periods = board.k - k0
        sent, lost = board.xcp_daq_counts()
        got, dropped = rec.samples()
    odt_bytes = [
        1 + sum(n for _, n in e) + (1 + xcp_daq.TIMESTAMP_BYTES if j == 0 else 0) for j, e in enumerate(rec.odts)
    ]
    frame = [4 + b + b % 2 + 2 for b in odt_bytes]  # LEN, CTR, DTO, fill, checksum
    line_bytes_s = baud / 10
    return {
        "signals": k,
        "odts": len(rec.odts),
        "board_time_s": periods / board.sample_hz,
        "samples_per_s": len(got) / dt,
        "lost_dtos_per_s": (lost - lost0) / dt,
        "dtos_per_s": (sent - sent0) / dt,
        "line_fraction": len(got) * sum(frame) / dt / line_bytes_s,
        "line_fraction_10k": sum(frame) * board.sample_hz / line_bytes_s,
        "payload_fraction": 8 * k / sum(frame),
        "dropped": dropped,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--signals", type=int, nargs="+", default=[1, 3])
    ap.add_argument("--prescaler", type=int, default=10)
    args = ap.parse_args()
    print(f"SHORT_UPLOAD round trip over SxI on a pty: {round_trip():.3f} ms (median of 500)")
    for k in args.signals:
        r = daq(k, args.seconds, args.prescaler)
        print(
            f"K={r['signals']} ({r['odts']} DTOs a sample), prescaler {args.prescaler}: board time "
            f"{r['board_time_s']:.2f} s in {args.seconds} s; {r['samples_per_s']:.0f} samples/s received, "
            f"{r['lost_dtos_per_s']:.0f} DTOs/s lost; {100 * r['line_fraction']:.0f} % of the 921 600 baud line; "
            f"at 10 kHz it would take {100 * r['line_fraction_10k']:.0f} % (payload {100 * r['payload_fraction']:.0f} %)"
        )


if __name__ == "__main__":
    main()
