"""What every ``hilkit board`` command shares: option domains, the link options, the host
session and the failure report (exit 3: the board did not act, 4: it may have)."""

from __future__ import annotations

import sys
from pathlib import Path

from firmware_model.inputs import Arg, InputError, Real
from hil import protocol
from hil.transport import Link

#: option domains (firmware_model.inputs: finite, in range, or one line and exit 2)
TIMEOUT, RETRIES, BAUD = Arg(protocol.TIMEOUT_S), Arg(protocol.RETRIES), Arg(protocol.BAUDRATE)
FINITE = Arg(Real(ge=-1e15, le=1e15))  # a physical value; its code range is checked against the spec
LINK = Arg(Link())
LINK_LOSS = Arg(Real(gt=0, le=600))  # seconds a read-out or a flash rides out a silent or dropped link


def spec_params(args, axis: int = 0):
    """The Params of ``--spec``: a drive spec's, or of a system spec (hil.arm_board.system_of)
    its joint ``axis``'s (every joint of one build: its formats are all the board's)."""
    from firmware_model.build import load_params
    from firmware_model.spec.schema import SpecError
    from hil.arm_board import system_of

    try:
        system = system_of(getattr(args, "spec", None))
    except SpecError as e:
        raise InputError("--spec", "", str(e)) from None
    if system is None:
        return load_params(getattr(args, "spec", None))
    from firmware_model.build.axes import system_build

    axes = system_build(system).axes
    if axis >= len(axes):
        raise InputError("--axis", "", f"{axis}: the system {args.spec} has {len(axes)} axes (0..{len(axes) - 1})")
    return axes[axis]


def open_board(args):
    from hil.host import Board
    from hil.transport import open_transport

    kw = {"node": args.node} if args.link.startswith("can:") else {}
    if args.link.startswith("rs485:"):
        kw = {"baudrate": args.baudrate, "rs485": args.rs485_mode}
    h = Board(
        open_transport(args.link, **kw),
        node=args.node,
        timeout=args.timeout,
        retries=args.retries,
        link_loss_s=getattr(args, "link_loss", None),
    )
    vars(args).setdefault("_boards", []).append(h)  # what it did is reported by board_command on a failure
    return h


def option_code(params, channel: str, value: float, option: str) -> int:
    """``value`` (the channel's unit) as its board code, or the refusal naming ``option``."""
    from hil.protocol import channel_code

    try:
        return channel_code(params, channel, value)
    except ValueError as e:
        raise InputError(option, "", str(e)) from None


#: exit code of a board command that failed after the board may have acted (3: it did not)
EXIT_MAY_HAVE_ACTED = 4


def outcome_line(args) -> str | None:
    """The line saying what the board may have done (None: it did not act), and how to check."""
    from hil.host import describe_outcome

    merged: dict[str, list[int]] = {}
    for h in vars(args).get("_boards", []):
        for cmd, counts in h.outcome.items():
            m = merged.setdefault(cmd, [0, 0])
            m[0], m[1] = m[0] + counts[0], m[1] + counts[1]
    acted = describe_outcome(merged)
    if not acted:
        return None
    link = f"--link {args.link}" + (f" --node {args.node}" if args.node != protocol.PROTO.node_default else "")
    checks = [f"`hilkit board log {link}`"]
    if "param_write" in merged or "xcp calibration" in merged:
        checks.append(f"`hilkit board params {link}`")
    if "reset" in merged or any(c.startswith(("flash_", "xcp program")) for c in merged):
        checks.append(f"`hilkit board identify {link}`")
    moving = f"; the axis may be moving: `hilkit board stop {link}`" if "motion_start" in merged else ""
    return f"hilkit: board: the board may have acted: {', '.join(acted)} -- check with {' or '.join(checks)}{moving}"


def board_command(fn):
    """A board command's failure as one line and its exit code (the module doc): 3 when the
    board did not act, 4 with a second line naming what it may have done and how to check."""

    def wrapped(args):
        from hil.host import BoardError, BoardTimeout, HashMismatch
        from hil.transport import TransportError
        from hil.xcp_host import EpkMismatch, XcpRefused, XcpTimeout

        vars(args)["_boards"] = []
        try:
            return fn(args)
        except (HashMismatch, EpkMismatch) as e:
            msg, rc = f"hilkit: board: {e}", 1
        except (BoardTimeout, BoardError, TransportError, XcpRefused, XcpTimeout) as e:
            msg, rc = f"hilkit: board: {e}", 3
        except (KeyError, ValueError) as e:
            msg, rc = f"hilkit: board: bad argument: {e}", 2
        print(msg, file=sys.stderr)
        acted = outcome_line(args)
        if acted:
            print(acted, file=sys.stderr)
            return EXIT_MAY_HAVE_ACTED
        if rc == 3:
            print("hilkit: board: the board did not act: no request that changes its state was sent", file=sys.stderr)
        return rc

    return wrapped


def spec_option(p) -> None:
    p.add_argument("--spec", metavar="FILE", type=Path, default=None, help="drive spec (default: the paper's)")


def link_options(p, required: bool = True) -> None:
    """--link and how to reach the board over it (node, timeout, retries, RS485 line)."""
    p.add_argument(
        "--link",
        required=required,
        default=None,
        metavar="KIND:CHANNEL",
        type=LINK,
        help="rs485:PORT (pyserial device or URL) or can:INTERFACE:CHANNEL",
    )
    p.add_argument(
        "--node", type=Arg(protocol.NODE), default=protocol.PROTO.node_default, help="board node address (0..127)"
    )
    p.add_argument("--timeout", type=TIMEOUT, default=protocol.PROTO.timeout_s, help="seconds per attempt")
    p.add_argument("--retries", type=RETRIES, default=protocol.PROTO.retries, help="repeats after a timeout")
    p.add_argument("--baudrate", type=BAUD, default=115200, help="RS485 baud rate")
    p.add_argument(
        "--rs485-mode",
        choices=["auto", "on", "off"],
        default="auto",
        help="RS485 RTS direction control (ptys refuse it; auto falls back)",
    )


def protocol_options(p, what: str) -> None:
    """--protocol bench|xcp (``what``: the help) and --a2l FILE, the board's A2L for xcp."""
    p.add_argument("--protocol", choices=["bench", "xcp"], default="bench", help=what)
    p.add_argument(
        "--a2l", type=Path, metavar="FILE", default=None, help="the board's A2L (hilkit a2l), for --protocol xcp"
    )


def link_loss_option(p, what: str) -> None:
    from hil.host import LINK_LOSS_S

    p.add_argument("--link-loss", type=LINK_LOSS, default=LINK_LOSS_S, metavar="S", help=what)
