"""``hilkit board daq``: a DAQ recording of A2L MEASUREMENTs through pyxcp (the board's XCP slave on
SxI or CAN), written as MF4 (or npz / CSV) with the A2L's units and conversions."""

from __future__ import annotations

import time
from pathlib import Path

from firmware_model.inputs import Arg, InputError, Int, Real, output_file
from hil import protocol

from ._common import LINK, TIMEOUT, board_command
from .session import read_a2l

SECONDS = Arg(Real(gt=0, le=3600))
PRESCALER = Arg(Int(ge=1, le=255))


@board_command
def cmd_daq(args) -> int:
    from hil import a2l
    from hil.xcp_host import DaqRecording, XcpBoard

    text, _ = read_a2l(args)
    meas = a2l.measured(text)
    names = [s.strip() for s in args.signals.split(",")]
    for n in names:
        if n not in meas:
            raise InputError("--signals", "", f"{n!r}: no MEASUREMENT of that name in {args.a2l}")
    if len(set(names)) != len(names):
        raise InputError("--signals", "", f"{args.signals!r}: a MEASUREMENT named twice")
    out = output_file(args.out, "--out", (".mf4", ".npz", ".csv"))
    with XcpBoard(args.link, text, node=args.node, timeout=args.timeout) as xb:
        vars(args)["_boards"].append(xb)
        rec = DaqRecording(xb, names, args.prescaler)
        rec.start()
        try:
            time.sleep(args.seconds)
        finally:
            rec.stop()
        tr = rec.trace()
    path = tr.save(out)
    m = tr.meta
    print(
        f"recorded {m['samples']} samples of {', '.join(names)} over XCP on {xb.transport.upper()} "
        f"(velocity-loop event, prescaler {args.prescaler}, {len(rec.odts)} DTOs each): "
        f"{m['counter_gaps']} counter gaps ({m['samples_missed']} samples missed), "
        f"{'?' if m['dtos_lost'] < 0 else m['dtos_lost']} DTOs lost on the link, {m['dtos_copied']} copies dropped, "
        f"{m['dtos_dropped']} DTOs dropped, {m['samples_unconfirmed']} samples unconfirmed, {m['overloads']} overload flags"
    )
    print(f"wrote: {path}")
    lost = ("counter_gaps", "dtos_dropped", "samples_unconfirmed", "overloads")
    return 0 if m["samples"] and not any(m[k] for k in lost) and m["dtos_lost"] <= 0 else 1


def add(bs) -> None:
    p = bs.add_parser(
        "daq",
        help="record A2L MEASUREMENTs by XCP DAQ (pyxcp) at the velocity-loop event, write MF4",
        description="Configure one XCP DAQ list of the A2L's MEASUREMENTs on the velocity-loop event "
        "(DTO CTR and timestamps), record for --seconds, write the samples with the A2L's units and "
        "conversions. XCP on SxI over rs485:, on CAN over can:. Exit 1 when samples were lost.",
    )
    p.add_argument(
        "--link", required=True, metavar="KIND:CHANNEL", type=LINK, help="rs485:PORT or can:INTERFACE:CHANNEL"
    )
    p.add_argument(
        "--node", type=Arg(protocol.NODE), default=protocol.PROTO.node_default, help="board node address (CAN ids)"
    )
    p.add_argument("--timeout", type=TIMEOUT, default=protocol.PROTO.timeout_s, help="seconds per XCP command")
    p.add_argument("--a2l", type=Path, metavar="FILE", required=True, help="the board's A2L (hilkit a2l)")
    p.add_argument("--signals", default="omega,omega_ref,iq_ref", help="comma list of the A2L's MEASUREMENT names")
    p.add_argument("--seconds", type=SECONDS, default=1.0, help="how long to record (wall time)")
    p.add_argument("--prescaler", type=PRESCALER, default=1, help="sample every N-th velocity-loop period")
    p.add_argument("--out", type=Path, default=Path("daq.mf4"), help=".mf4 (ASAM MDF 4), .npz or .csv")
    p.set_defaults(func=cmd_daq)
