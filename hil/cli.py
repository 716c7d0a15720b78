"""``hilkit board ...``: the bench harness from the command line.

    hilkit board emulate --rs485 /tmp/hil-rs485 --can virtual:hil0     # an emulated board
    hilkit board identify --link rs485:/tmp/hil-rs485
    hilkit board params --link rs485:/tmp/hil-rs485 [--write]
    hilkit board step --link can:udp_multicast:239.74.163.2 --velocity-rpm 300
    hilkit board capture --link rs485:/tmp/hil-rs485 --channels omega,iq_ref --trigger omega \\
        --level 50 --pre 200 --length 2000 --step-velocity-rpm 300 --out cap.npz
    hilkit board log --link rs485:/tmp/hil-rs485

Exit codes: 0 success; 1 the board answered but the check failed (hash or codes differ);
2 bad arguments; 3 link or board error (timeout, refused), with one message naming the link.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path


def _spec_params(args):
    from firmware_model.params import load_params

    return load_params(getattr(args, "spec", None))


def _host(args):
    from .host import Board
    from .transport import open_transport

    kw = {"node": args.node} if args.link.startswith("can:") else {}
    if args.link.startswith("rs485:"):
        kw = {"baudrate": args.baudrate, "rs485": args.rs485_mode}
    return Board(open_transport(args.link, **kw), node=args.node, timeout=args.timeout, retries=args.retries)


def _code(params, channel: str, value: float) -> int:
    from . import protocol as P

    ch = P.PROTO.channels[channel]
    if not ch.signal:
        return round(value)
    base = params.spec["base"][ch.base] if ch.base else 1.0
    return round(value / base * 2 ** params.signals[ch.signal].fmt.f)


def _run(fn):
    def wrapped(args):
        from .host import BoardError, BoardTimeout, HashMismatch
        from .transport import TransportError

        try:
            return fn(args)
        except HashMismatch as e:
            print(f"hilkit: board: {e}", file=sys.stderr)
            return 1
        except (BoardTimeout, BoardError, TransportError) as e:
            print(f"hilkit: board: {e}", file=sys.stderr)
            return 3
        except (KeyError, ValueError) as e:
            print(f"hilkit: board: bad argument: {e}", file=sys.stderr)
            return 2
    return wrapped


def cmd_emulate(args) -> int:
    import serial

    from .emulator import BoardThread, CanLink, EmulatedBoard, PtyLink

    params = _spec_params(args)
    board = EmulatedBoard(params, node=args.node, load_nm=args.load_nm)
    links, where = [], []
    if args.rs485:
        p = Path(args.rs485)
        if p.exists() and not p.is_symlink():
            links.append(PtyLink(serial_port=serial.serial_for_url(args.rs485, timeout=0)))
            where.append(f"rs485={args.rs485}")
        else:  # a new pty pair; PATH becomes a symlink to its slave (as socat's link=)
            link, slave = PtyLink.open_pty()
            if p.is_symlink():
                p.unlink()
            os.symlink(slave, p)
            links.append(link)
            where.append(f"rs485={p} -> {slave}")
    if args.can:
        iface, _, chan = args.can.partition(":")
        links.append(CanLink(iface, chan, frame_gap_s=args.frame_gap_us * 1e-6))
        where.append(f"can={args.can} ids 0x{0x600 + args.node:03X}/0x{0x580 + args.node:03X}")
    if not links:
        print("hilkit: board emulate: give --rs485 and/or --can", file=sys.stderr)
        return 2
    bt = BoardThread(board, links, speed=args.speed)
    signal.signal(signal.SIGTERM, lambda *_: bt.stop.set())
    print(f"ready: emulated board node {args.node}, spec hash {params.spec_hash32:#010x}, "
          f"{' '.join(where)} (ideal current loop plant)", flush=True)
    with bt:
        try:
            while not bt.stop.wait(0.2):
                pass
        except KeyboardInterrupt:
            pass
    if args.rs485 and Path(args.rs485).is_symlink():
        Path(args.rs485).unlink()
    return 0


@_run
def cmd_identify(args) -> int:
    with _host(args) as h:
        i = h.identify()
        print(f"node {i['node']}: firmware {i['fw_major']}.{i['fw_minor']}.{i['fw_patch']}, protocol "
              f"{i['proto_version']}, spec hash {i['spec_hash32']:#010x}, {i['n_params']} parameters, "
              f"{i['n_channels']} capture channels, ring {i['ring_words']} words at {i['sample_hz']} Hz "
              f"(round trip {h.last_rtt_s * 1e3:.2f} ms)")
    return 0


@_run
def cmd_params(args) -> int:
    params = _spec_params(args)
    with _host(args) as h:
        if args.write:
            n = h.write_param_set(params)
            print(f"wrote {n} parameters (spec hash {params.spec_hash32:#010x})")
        hsh, codes = h.read_params()
        want = [c.code for c in params.coefs.values()]
        bad = 0
        for c, code in zip(params.coefs.values(), codes):
            mark = "" if code == c.code else f"   spec: {c.code}"
            bad += bool(mark)
            print(f"  {c.name:18s} {str(c.fmt):10s} {code:>20d}{mark}")
        same = hsh == params.spec_hash32 and codes == want
        print(f"board spec hash {hsh:#010x}, spec {params.spec_hash32:#010x}: "
              f"{'equal' if same else f'DIFFERENT ({bad} codes)'}")
    return 0 if same else 1


@_run
def cmd_step(args) -> int:
    params = _spec_params(args)
    with _host(args) as h:
        if args.velocity_rpm is not None:
            h.start("velocity", _code(params, "omega_ref", args.velocity_rpm), args.controller)
        else:
            h.start("position", _code(params, "theta_ref", args.position_turns), args.controller)
        print("started")
    return 0


@_run
def cmd_stop(args) -> int:
    with _host(args) as h:
        h.stop()
        print("stopped")
    return 0


@_run
def cmd_capture(args) -> int:
    import time

    from .host import capture_to_trace

    params = _spec_params(args)
    chans = [c.strip() for c in args.channels.split(",") if c.strip()]
    with _host(args) as h:
        n = h.arm(chans, trigger=args.trigger, level_code=_code(params, args.trigger, args.level),
                  edge=args.edge, pre_trigger=args.pre, length=args.length, decimation=args.decimation)
        if args.step_velocity_rpm is not None:
            time.sleep(args.pre * args.decimation / params.spec["rates"]["velocity_loop_hz"] + 0.05)
            h.start("velocity", _code(params, "omega_ref", args.step_velocity_rpm), args.controller)
        st = h.wait_capture(args.wait)
        t0 = time.monotonic()
        cap = h.read_capture(st)
        dt = time.monotonic() - t0
        tr = capture_to_trace(cap, params, {"link": args.link})
        out = tr.save(args.out)
        print(f"captured {n} samples x {len(chans)} channels, {st['n_bytes']} bytes read in {dt:.3f} s "
              f"({st['n_bytes'] / dt / 1e3:.0f} kB/s), CRC-32 {cap.crc32:#010x} ok: wrote {out}")
    return 0


@_run
def cmd_log(args) -> int:
    with _host(args) as h:
        for e in h.read_log():
            print(f"{e['seq']:6d} {e['t_us'] / 1e6:12.6f} s  {e['text']}")
    return 0


def add_board_parser(sub) -> None:
    """Add ``hilkit board ...`` to the ``hilkit`` subcommands ``sub``."""
    from . import protocol as P
    from .host import CONTROLLERS, EDGES

    bp = sub.add_parser("board", help="the bench board over RS485/CAN (or an emulated one)",
                        description="Talk to a bench board over RS485 (pyserial) or CAN (python-can), "
                                    "or run an emulated board (the real firmware C, gcc) with a plant.")
    bs = bp.add_subparsers(dest="board_command", required=True, metavar="SUBCOMMAND")

    def spec(p):
        p.add_argument("--spec", metavar="FILE", type=Path, default=None, help="drive spec (default: the paper's)")

    def link(p):
        p.add_argument("--link", required=True, metavar="KIND:CHANNEL",
                       help="rs485:PORT (pyserial device or URL) or can:INTERFACE:CHANNEL")
        p.add_argument("--node", type=int, default=P.PROTO.node_default, help="board node address")
        p.add_argument("--timeout", type=float, default=P.PROTO.timeout_s, help="seconds per attempt")
        p.add_argument("--retries", type=int, default=P.PROTO.retries, help="repeats after a timeout")
        p.add_argument("--baudrate", type=int, default=115200, help="RS485 baud rate")
        p.add_argument("--rs485-mode", choices=["auto", "on", "off"], default="auto",
                       help="RS485 RTS direction control (ptys refuse it; auto falls back)")

    em = bs.add_parser("emulate", help="run an emulated board until SIGTERM/Ctrl-C",
                       description="The firmware C (protocol, parameters, capture, outer loops) built "
                                   "with gcc, with an ideal-current-loop plant, in simulated time.")
    spec(em)
    em.add_argument("--rs485", metavar="PTY", help="a new pty pair, its slave linked at PTY (or an existing port)")
    em.add_argument("--can", metavar="IFACE:CHANNEL", help="python-can bus, e.g. virtual:hil0, udp_multicast:239.74.163.2")
    em.add_argument("--node", type=int, default=P.PROTO.node_default)
    em.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second")
    em.add_argument("--load-nm", type=float, default=0.0, help="constant load torque (N m)")
    em.add_argument("--frame-gap-us", type=float, default=0.0, help="pause between sent CAN frames")
    em.set_defaults(func=cmd_emulate)

    p = bs.add_parser("identify", help="firmware version and spec hash")
    link(p)
    p.set_defaults(func=cmd_identify)

    p = bs.add_parser("params", help="read (and --write) the coefficient table, compare with the spec")
    link(p)
    spec(p)
    p.add_argument("--write", action="store_true", help="write the spec's set first (refused on hash mismatch)")
    p.set_defaults(func=cmd_params)

    p = bs.add_parser("step", help="start a step (velocity or position)")
    link(p)
    spec(p)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--velocity-rpm", type=float)
    g.add_argument("--position-turns", type=float)
    p.add_argument("--controller", choices=list(CONTROLLERS), default="rcsmc")
    p.set_defaults(func=cmd_step)

    p = bs.add_parser("stop", help="stop the motion (iq_ref = 0)")
    link(p)
    p.set_defaults(func=cmd_stop)

    p = bs.add_parser("capture", help="arm a triggered capture, read it out, save a Trace")
    link(p)
    spec(p)
    p.add_argument("--channels", default="omega,omega_ref,iq_ref", help=f"comma list of {', '.join(P.PROTO.channels)}")
    p.add_argument("--trigger", default="omega", choices=list(P.PROTO.channels))
    p.add_argument("--level", type=float, default=0.0, help="trigger level in the channel's unit")
    p.add_argument("--edge", choices=list(EDGES), default="rising")
    p.add_argument("--pre", type=int, default=100, help="samples before the trigger")
    p.add_argument("--length", type=int, default=1000, help="samples in all")
    p.add_argument("--decimation", type=int, default=1)
    p.add_argument("--wait", type=float, default=10.0, help="seconds to wait for the trigger")
    p.add_argument("--step-velocity-rpm", type=float, default=None, help="start a velocity step once armed")
    p.add_argument("--controller", choices=list(CONTROLLERS), default="rcsmc")
    p.add_argument("--out", type=Path, default=Path("capture.npz"), help=".npz or .csv")
    p.set_defaults(func=cmd_capture)

    p = bs.add_parser("log", help="the board's event log")
    link(p)
    p.set_defaults(func=cmd_log)
