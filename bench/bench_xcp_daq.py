"""XCP DAQ figures against the emulated board in real time (its thread at speed 1: the velocity
loop's 10 kHz event): for K int64 signals of the loop state in one list (DTO CTR + timestamp), the
DTOs the slave queues per second, the ones a sniffer receives off python-can ``virtual`` and the
ones lost to the board's full CAN buffer (counted by the slave, flagged in the next PID); and what
the same list would take of a 1 Mbit/s classical CAN bus (the virtual bus has no bit rate).

    python bench/bench_xcp_daq.py [--seconds 2] [--signals 1 3 6]

The machines are shared: read ratios within one run.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import tempfile
import time
from pathlib import Path

#: bits of a classical CAN data frame with n data bytes, 11-bit id, without stuffing:
#: SOF, id, RTR, IDE, r0, DLC, data, CRC, CRC delimiter, ACK, ACK delimiter, EOF, intermission
FRAME_OVERHEAD_BITS = 1 + 11 + 1 + 1 + 1 + 4 + 15 + 1 + 1 + 1 + 7 + 3


def run(k: int, seconds: float, chan: str) -> dict:
    import can
    from pyxcp.config import create_application_from_config
    from pyxcp.master import Master

    from firmware_model.build import load_params
    from firmware_model.sim.firmware import EPK_SYMBOL, board_image, board_symbol_address, loop_state_names
    from hil import a2l, protocol, xcp_daq
    from hil.emulator import BoardThread, CanLink, EmulatedBoard

    params = load_params(None)
    elf = board_image(params)
    with tempfile.TemporaryDirectory() as tmp:
        a2l.write(params, Path(tmp) / "board.a2l", elf)
        addr = a2l.measurement_addresses((Path(tmp) / "board.a2l").read_text())
    types = {o.name: o.datatype for o in a2l.measurements(params)}
    names = [n for n in loop_state_names(params) if types[n] == "A_INT64"][:k]
    x, node = protocol.PROTO.xcp, protocol.PROTO.node_default
    board = EmulatedBoard(params, xcp_base=board_symbol_address(elf), xcp_epk=board_symbol_address(elf, EPK_SYMBOL))
    app = create_application_from_config(xcp_daq.pyxcp_can_config("virtual", chan, node), log_level=logging.ERROR)
    mode = xcp_daq.DTO_CTR | xcp_daq.TIMESTAMP
    odts = xcp_daq.odt_entries([addr[n] for n in names], mode)
    with (
        can.Bus(interface="virtual", channel=chan) as sniffer,
        BoardThread(board, [CanLink("virtual", chan)], speed=1.0),
        Master("can", config=app) as xm,
    ):
        xm.connect()
        xcp_daq.configure(xm, odts, mode)
        received = 0
        sent0, lost0 = board.xcp_daq_counts()
        k0 = board.k
        xm.startStopSynch(0x01)
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            msg = sniffer.recv(timeout=0.1)
            if msg is not None and msg.arbitration_id == x["can_id_slave_base"] + node and msg.data[0] < 0xFC:
                received += 1
        dt = time.monotonic() - t0
        sent, lost = board.xcp_daq_counts()
        periods = board.k - k0
        xm.startStopSynch(0x00)
        xm.disconnect()
    dto_bytes = [1 + sum(n for _, n in e) + (5 if j == 0 else 0) for j, e in enumerate(odts)]
    bits = sum(FRAME_OVERHEAD_BITS + 8 * b for b in dto_bytes)  # one sample's frames
    return {
        "signals": k,
        "odts": len(odts),
        "board_time_s": periods / board.sample_hz,
        "queued_per_s": (sent - sent0) / dt,
        "received_per_s": received / dt,
        "lost_per_s": (lost - lost0) / dt,
        "lost_fraction": (lost - lost0) / max(1, sent - sent0 + lost - lost0),
        "can_1m_bus_load_10k": bits * board.sample_hz / 1e6,
        "can_1m_min_prescaler": math.ceil(bits * board.sample_hz / 1e6),
        "can_1m_payload_fraction": 8 * k * 8 / bits,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--signals", type=int, nargs="+", default=[1, 3, 6])
    args = ap.parse_args()
    for k in args.signals:
        r = run(k, args.seconds, f"bench_daq_{os.getpid()}_{k}")
        print(
            f"K={r['signals']} ({r['odts']} ODTs): board time {r['board_time_s']:.2f} s in {args.seconds} s; "
            f"DTOs queued {r['queued_per_s']:.0f}/s, received {r['received_per_s']:.0f}/s, "
            f"lost {r['lost_per_s']:.0f}/s ({100 * r['lost_fraction']:.1f} %); "
            f"on 1 Mbit/s CAN at 10 kHz: {100 * r['can_1m_bus_load_10k']:.0f} % of the line "
            f"(prescaler >= {r['can_1m_min_prescaler']}), payload {100 * r['can_1m_payload_fraction']:.0f} % of its bits"
        )


if __name__ == "__main__":
    main()
