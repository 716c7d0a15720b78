"""``hilkit board ...``: the bench harness from the command line.

    hilkit board emulate --rs485 /tmp/hil-rs485 --can virtual:hil0     # an emulated board
    hilkit board identify --link rs485:/tmp/hil-rs485
    hilkit board params --link rs485:/tmp/hil-rs485 [--write]
    hilkit board step --link can:udp_multicast:239.74.163.2 --velocity-rpm 300
    hilkit board capture --link rs485:/tmp/hil-rs485 --channels omega,iq_ref --trigger omega \\
        --level 50 --pre 200 --length 2000 --step-velocity-rpm 300 --out cap.npz
    hilkit board log --link rs485:/tmp/hil-rs485
    hilkit board image fw.bin --target dsp --version 0.2.0 --out fw.hkimg   # pack an image
    hilkit board flash fw.hkimg --link can:virtual:hil0 [--bench bench.toml]
    hilkit board run examples/bench.toml [--out DIR] [--force-flash] [--quiet]  # flash, step, capture, compare

Exit codes: 0 success; 1 the board answered but the check failed (hash or codes differ);
2 bad arguments; 3 link or board error (timeout, refused), with one message naming the link.
"""

from __future__ import annotations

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


PLANT_TEXT = {"ideal": "ideal current loop", "fpga": "bit-true FPGA current loop + float PMSM"}


def cmd_emulate(args) -> int:
    import serial

    from .emulator import BoardThread, CanLink, EmulatedBoard, PtyLink

    params = _spec_params(args)
    flash = None
    if args.flash is not None:  # the board's flash kept in a file across runs (a power cycle)
        from .emulator import firmware_lib

        n = firmware_lib().mc_fw_emu_flash_bytes()
        flash = bytearray(args.flash.read_bytes()) if args.flash.exists() else bytearray(b"\xff" * n)
        if len(flash) != n:
            print(f"hilkit: board emulate: {args.flash}: {len(flash)} bytes, expected a {n}-byte flash file",
                  file=sys.stderr)
            return 2
    board = EmulatedBoard(params, node=args.node, load_nm=args.load_nm, flash=flash, plant=args.plant)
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
          f"{' '.join(where)} ({PLANT_TEXT[args.plant]} plant)", flush=True)
    with bt:
        try:
            while not bt.stop.wait(0.2):
                pass
        except KeyboardInterrupt:
            pass
    if args.rs485 and Path(args.rs485).is_symlink():
        Path(args.rs485).unlink()
    if flash is not None:
        tmp = args.flash.with_name(f".{args.flash.name}.tmp")
        tmp.write_bytes(bytes(board.flash))
        os.replace(tmp, args.flash)
    return 0


@_run
def cmd_identify(args) -> int:
    with _host(args) as h:
        i = h.identify()
        print(f"node {i['node']}: firmware {i['fw_major']}.{i['fw_minor']}.{i['fw_patch']}, protocol "
              f"{i['proto_version']}, spec hash {i['spec_hash32']:#010x}, build hash {i['build_hash32']:#010x}, "
              f"{i['n_params']} parameters, "
              f"{i['n_channels']} capture channels, ring {i['ring_words']} words at {i['sample_hz']} Hz "
              f"(round trip {h.last_rtt_s * 1e3:.2f} ms)")
        if i["image_bank"] == 0xFF:
            print("  image: none committed")
        else:
            from .image import version_str

            print(f"  image: {version_str(i['image_version'])}, {i['image_length']} bytes, CRC-32 "
                  f"{i['image_crc32']:#010x}, bank {'AB'[i['image_bank']]}")
    return 0


@_run
def cmd_params(args) -> int:
    params = _spec_params(args)
    with _host(args) as h:
        if args.write:
            n = h.write_param_set(params)
            print(f"wrote {n} parameters (build hash {params.build_hash32:#010x}, "
                  f"spec hash {params.spec_hash32:#010x})")
        hsh, codes = h.read_params()
        want = [c.code for c in params.coefs.values()]
        bad = 0
        for c, code in zip(params.coefs.values(), codes):
            mark = "" if code == c.code else f"   spec: {c.code}"
            bad += bool(mark)
            print(f"  {c.name:18s} {str(c.fmt):10s} {code:>20d}{mark}")
        same = hsh == params.build_hash32 and codes == want
        print(f"board build hash {hsh:#010x}, spec's {params.build_hash32:#010x}: "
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
def cmd_reset(args) -> int:
    with _host(args) as h:
        i = h.reset()
        image = "no image committed" if i["image_bank"] == 0xFF else (
            f"image CRC-32 {i['image_crc32']:#010x} from bank {'AB'[i['image_bank']]}")
        print(f"node {i['node']} restarted: firmware {i['fw_major']}.{i['fw_minor']}.{i['fw_patch']}, {image}")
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


def cmd_image(args) -> int:
    from . import image as I

    try:
        if args.target is None:  # check an existing image
            img = I.load(args.file)
            print(f"{args.file}: ok: {img}")
            return 0
        payload = Path(args.file).read_bytes()
        img = I.Image(args.target, I.parse_version(args.version), payload, args.name or "")
        out = img.save(args.out or Path(args.file).with_suffix(".hkimg"))
    except I.ImageError as e:
        print(f"hilkit: board image: {e}", file=sys.stderr)
        return 1
    except (OSError, ValueError) as e:
        print(f"hilkit: board image: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out}: {img}")
    return 0


def cmd_flash(args) -> int:
    import time

    from . import image as I
    from . import flash as F
    from .host import BoardError, BoardTimeout
    from .transport import TransportError

    try:
        img = I.load(args.image)
    except I.ImageError as e:
        print(f"hilkit: board flash: {e}", file=sys.stderr)
        return 2
    try:
        bench = F.load_bench(args.bench) if args.bench else {}
        if bench and F.vendor_section(bench, img.target):
            cmd = F.vendor_flash(bench, img)
            print(f"flashed {img} with: {' '.join(cmd)}")
            return 0
    except F.FlashError as e:
        print(f"hilkit: board flash: {e}", file=sys.stderr)
        return 3
    if not args.link:
        print(f"hilkit: board flash: no vendor tool for the {img.target} in a bench file: give --link", file=sys.stderr)
        return 2
    last = [0.0]

    def progress(done, total):
        now = time.monotonic()
        if done == total or now - last[0] > 0.5:
            last[0] = now
            print(f"\r  {done}/{total} blocks ({100 * done / max(total, 1):5.1f} %)", end="" if done < total else "\n",
                  file=sys.stderr, flush=True)

    try:
        with _host(args) as h:
            r = F.flash_with_resume(h, img, progress=None if args.quiet else progress, resumes=args.resumes,
                                    skip_same=not args.force, commit=not args.no_commit)
    except (BoardTimeout, BoardError, TransportError, F.FlashError) as e:
        print(f"\nhilkit: board flash: {e} (run again to resume)", file=sys.stderr)
        return 3
    for n in r.notes:
        print(n)
    if not r.skipped:
        rate = r.bytes_sent / r.seconds / 1e3 if r.seconds else 0.0
        print(f"flashed {img} to bank {'AB'[r.bank]}: {r.blocks_sent}/{r.blocks_total} blocks sent "
              f"({r.resends} re-sent, {r.attempts} attempt(s){', resumed' if r.resumed else ''}) in {r.seconds:.2f} s "
              f"({rate:.0f} kB/s); {'committed, record seq ' + str(r.seq) + ': runs after a reset' if not args.no_commit else 'verified, not committed'}")
    if args.reset and not args.no_commit:
        try:
            with _host(args) as h:
                i = h.reset()
        except (BoardTimeout, BoardError, TransportError) as e:
            print(f"hilkit: board flash: reset: {e}", file=sys.stderr)
            return 3
        if i["image_crc32"] != img.crc32:
            print(f"hilkit: board flash: after its reset the board runs image CRC-32 {i['image_crc32']:#010x}, "
                  f"not {img.crc32:#010x}", file=sys.stderr)
            return 3
        print(f"reset: running {img} from bank {'AB'[i['image_bank']]}")
    return 0


def cmd_run(args) -> int:
    """A bench run (:mod:`hil.bench`): exit 0 every limit holds, 1 a limit failed, 2 bad bench
    file (nothing sent or written), 3 link or board error."""
    from . import bench as B
    from . import flash as F
    from .host import BoardError, BoardTimeout
    from .transport import TransportError

    try:
        bench = B.load_bench(args.bench, out=args.out)
        return B.run(bench, quiet=args.quiet, force_flash=args.force_flash)
    except B.BenchError as e:
        print(f"hilkit: bench error: {e}", file=sys.stderr)
        return 2
    except (BoardTimeout, BoardError, TransportError, F.FlashError) as e:
        partial = bench.out.with_name(bench.out.name + ".partial")
        print(f"hilkit: board run: {e}" + (f" (partial output kept in {partial})" if partial.exists() else ""),
              file=sys.stderr)
        return 3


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
                                   "with gcc, with a plant, in simulated time: an ideal current loop (fast) "
                                   "or the bit-true FPGA current loop and the float PMSM (--plant fpga: the "
                                   "simulator's sil loop, ~20x slower than real time).")
    spec(em)
    em.add_argument("--rs485", metavar="PTY", help="a new pty pair, its slave linked at PTY (or an existing port)")
    em.add_argument("--can", metavar="IFACE:CHANNEL", help="python-can bus, e.g. virtual:hil0, udp_multicast:239.74.163.2")
    em.add_argument("--node", type=int, default=P.PROTO.node_default)
    em.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second")
    em.add_argument("--load-nm", type=float, default=0.0, help="constant load torque (N m)")
    em.add_argument("--plant", choices=sorted(PLANT_TEXT), default="ideal",
                    help="ideal: iq = iq_ref, exact angle and speed; fpga: the bit-true FPGA and the float plant")
    em.add_argument("--frame-gap-us", type=float, default=0.0, help="pause between sent CAN frames")
    em.add_argument("--flash", type=Path, default=None, metavar="FILE",
                    help="keep the board's flash (bootloader banks) in FILE across runs")
    em.set_defaults(func=cmd_emulate)

    p = bs.add_parser("identify", help="firmware version and spec hash")
    link(p)
    p.set_defaults(func=cmd_identify)

    p = bs.add_parser("params", help="read (and --write) the coefficient table, compare with the spec")
    link(p)
    spec(p)
    p.add_argument("--write", action="store_true", help="write the spec's set first (refused unless the board's build hash is the spec's: "
                        "a spec differing only in runtime DSP gains is accepted)")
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

    p = bs.add_parser("reset", help="restart the board (RAM as at power-on, the newest committed image) "
                                    "and wait until it answers")
    link(p)
    p.set_defaults(func=cmd_reset)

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

    p = bs.add_parser("image", help="pack a payload into a hilkit image (or check an image)")
    p.add_argument("file", type=Path, help="payload (with --target) or an image to check")
    p.add_argument("--target", choices=["dsp", "fpga"], default=None)
    p.add_argument("--version", default="0.0.0", help="MAJOR.MINOR.PATCH")
    p.add_argument("--name", default="")
    p.add_argument("--out", type=Path, default=None)
    p.set_defaults(func=cmd_image)

    p = bs.add_parser("flash", help="flash an image: bootloader over --link, or the bench file's vendor tool",
                      description="Block bootloader over the link (resumable, verified, atomic commit), or "
                                  "UniFlash/DSLite, quartus_pgm, openFPGALoader when a bench file names one.")
    p.add_argument("image", type=Path)
    p.add_argument("--link", default=None, metavar="KIND:CHANNEL",
                   help="rs485:PORT or can:INTERFACE:CHANNEL (bootloader)")
    p.add_argument("--node", type=int, default=P.PROTO.node_default)
    p.add_argument("--timeout", type=float, default=P.PROTO.timeout_s)
    p.add_argument("--retries", type=int, default=P.PROTO.retries)
    p.add_argument("--baudrate", type=int, default=115200)
    p.add_argument("--rs485-mode", choices=["auto", "on", "off"], default="auto")
    p.add_argument("--bench", type=Path, default=None, help="bench file with [flash.dsp] / [flash.fpga] tools")
    p.add_argument("--resumes", type=int, default=3, help="reconnect-and-resume attempts after a lost link")
    p.add_argument("--force", action="store_true", help="flash even if the board runs this image")
    p.add_argument("--no-commit", action="store_true", help="stage and verify only")
    p.add_argument("--reset", action="store_true", help="restart the board into the committed image (reset command)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_flash)

    p = bs.add_parser("run", help="a bench run from a bench file: flash, parameters, step, capture, compare, limits",
                      description="Flash the image (skipped when the board has it), write and check the parameter "
                                  "set, run the step, read the capture out, simulate the step with the bit-true "
                                  "model and compare; traces, bus log and report in the output folder.")
    p.add_argument("bench", type=Path, help="bench file (TOML; see hil/README.md)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: the bench file's bench.out)")
    p.add_argument("--force-flash", action="store_true", help="flash even if the board has this image")
    p.add_argument("--quiet", action="store_true", help="the summary only")
    p.set_defaults(func=cmd_run)
