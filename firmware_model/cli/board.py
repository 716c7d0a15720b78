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

Exit codes (``board run``: see its own doc): 0 success; 1 the board answered but the check
failed (hash or codes differ); 2 bad arguments, one line naming the option, nothing sent;
3 link or board error (timeout, refused, link lost) and the board did not act: nothing that
changes its state was sent (a second line says so); 4 link or board error after the board may
have acted -- a parameter write, a motion start or stop, a capture arm, a reset or a flash step
was answered, or sent without an answer: a second line names them and how to check, e.g.
"the board may have acted: capture_arm answered, motion_start sent without an answer -- check
with `hilkit board log --link ...`".  A request repeated after a lost answer acts once (the
board's reply cache).  ``board capture`` and ``board flash`` ride out a link that stays silent
or down for up to ``--link-loss`` s (default 10): they reopen it and resume.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

from firmware_model.build import build_hash32
from firmware_model.inputs import Arg, InputError, Int, Real, output_file
from hil import protocol
from hil.transport import Link

#: option domains (firmware_model.inputs: finite, in range, or one line and exit 2)
TIMEOUT, RETRIES, BAUD = Arg(protocol.TIMEOUT_S), Arg(protocol.RETRIES), Arg(protocol.BAUDRATE)
FINITE = Arg(Real(ge=-1e15, le=1e15))  # a physical value; its code range is checked against the spec
LINK = Arg(Link())
LINK_LOSS = Arg(Real(gt=0, le=600))  # seconds a read-out or a flash rides out a silent or dropped link


def _spec_params(args):
    from firmware_model.build import load_params

    return load_params(getattr(args, "spec", None))


def _host(args):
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
    vars(args).setdefault("_boards", []).append(h)  # what it did is reported by _run on a failure
    return h


def _code(params, channel: str, value: float, option: str) -> int:
    """``value`` (the channel's unit) as its board code, or the refusal naming ``option``."""
    from hil.protocol import channel_code

    try:
        return channel_code(params, channel, value)
    except ValueError as e:
        raise InputError(option, "", str(e)) from None


#: exit code of a board command that failed after the board may have acted (3: it did not)
EXIT_MAY_HAVE_ACTED = 4


def _outcome(args) -> str | None:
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
    if "param_write" in merged:
        checks.append(f"`hilkit board params {link}`")
    if "reset" in merged or any(c.startswith("flash_") for c in merged):
        checks.append(f"`hilkit board identify {link}`")
    moving = f"; the axis may be moving: `hilkit board stop {link}`" if "motion_start" in merged else ""
    return f"hilkit: board: the board may have acted: {', '.join(acted)} -- check with {' or '.join(checks)}{moving}"


def _run(fn):
    """A board command's failure as one line and its exit code (the module doc): 3 when the
    board did not act, 4 with a second line naming what it may have done and how to check."""

    def wrapped(args):
        from hil.host import BoardError, BoardTimeout, HashMismatch
        from hil.transport import TransportError

        vars(args)["_boards"] = []
        try:
            return fn(args)
        except HashMismatch as e:
            msg, rc = f"hilkit: board: {e}", 1
        except (BoardTimeout, BoardError, TransportError) as e:
            msg, rc = f"hilkit: board: {e}", 3
        except (KeyError, ValueError) as e:
            msg, rc = f"hilkit: board: bad argument: {e}", 2
        print(msg, file=sys.stderr)
        acted = _outcome(args)
        if acted:
            print(acted, file=sys.stderr)
            return EXIT_MAY_HAVE_ACTED
        if rc == 3:
            print("hilkit: board: the board did not act: no request that changes its state was sent", file=sys.stderr)
        return rc

    return wrapped


PLANT_TEXT = {"ideal": "ideal current loop", "fpga": "bit-true FPGA current loop + float PMSM"}


def cmd_emulate(args) -> int:
    import serial

    from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink

    if not (args.rs485 or args.can):
        raise InputError("--rs485/--can", "", "give one or both: the links the board listens on")
    if args.can and (problem := Link().check(f"can:{args.can}")):
        raise InputError("--can", "", problem)
    rs485 = Path(args.rs485) if args.rs485 else None
    port = None
    if rs485 and (rs485.is_symlink() or not rs485.exists()):  # a new pty's link: a file made there
        output_file(rs485, "--rs485", ())
    elif rs485:  # an existing port, opened before anything is made (the flash file)
        try:
            port = serial.serial_for_url(args.rs485, timeout=0)
        except (serial.SerialException, OSError, ValueError) as e:
            raise InputError("--rs485", "", f"{rs485}: cannot open it as a serial port ({e})") from None
    params = _spec_params(args)
    flash = None
    if args.flash is not None:  # the board's flash in a file, written through: it survives a kill
        from hil.emulator import FlashFile, FlashFileError, firmware_lib

        try:
            flash = FlashFile(args.flash, firmware_lib().mc_fw_emu_flash_bytes())
        except FlashFileError as e:
            raise InputError("--flash", "", str(e)) from None
    board = EmulatedBoard(params, node=args.node, load_nm=args.load_nm, flash=flash, plant=args.plant)
    links: list[PtyLink | CanLink] = []
    where: list[str] = []
    if port is not None:
        links.append(PtyLink(serial_port=port))
        where.append(f"rs485={rs485}")
    elif rs485:  # a new pty pair; PATH becomes a symlink to its slave (as socat's link=)
        link, slave = PtyLink.open_pty()
        if rs485.is_symlink():
            rs485.unlink()
        os.symlink(slave, rs485)
        links.append(link)
        where.append(f"rs485={rs485} -> {slave}")
    if args.can:
        iface, _, chan = args.can.partition(":")
        links.append(CanLink(iface, chan, frame_gap_s=args.frame_gap_us * 1e-6))
        where.append(f"can={args.can} ids 0x{0x600 + args.node:03X}/0x{0x580 + args.node:03X}")
    bt = BoardThread(board, links, speed=args.speed)
    signal.signal(signal.SIGTERM, lambda *_: bt.stop.set())
    print(
        f"ready: emulated board node {args.node}, spec hash {params.spec_hash32:#010x}, "
        f"{' '.join(where)} ({PLANT_TEXT[args.plant]} plant)",
        flush=True,
    )
    with bt:
        try:
            while not bt.stop.wait(0.2):
                pass
        except KeyboardInterrupt:
            pass
    if args.rs485 and Path(args.rs485).is_symlink():
        Path(args.rs485).unlink()
    if flash is not None:
        flash.close()  # every program is in the file already; msync and unlock
    return 0


@_run
def cmd_identify(args) -> int:
    with _host(args) as h:
        i = h.identify()
        print(
            f"node {i['node']}: firmware {i['fw_major']}.{i['fw_minor']}.{i['fw_patch']}, protocol "
            f"{i['proto_version']}, spec hash {i['spec_hash32']:#010x}, build hash {i['build_hash32']:#010x}, "
            f"{i['n_params']} parameters, "
            f"{i['n_channels']} capture channels, ring {i['ring_words']} words at {i['sample_hz']} Hz "
            f"(round trip {h.last_rtt_s * 1e3:.2f} ms)"
        )
        if i["image_bank"] == 0xFF:
            print("  image: none committed")
        else:
            from hil.image import version_str

            print(
                f"  image: {version_str(i['image_version'])}, {i['image_length']} bytes, CRC-32 "
                f"{i['image_crc32']:#010x}, bank {'AB'[i['image_bank']]}"
            )
    return 0


@_run
def cmd_params(args) -> int:
    params = _spec_params(args)
    with _host(args) as h:
        if args.write:
            n = h.write_param_set(params)
            print(
                f"wrote {n} parameters (build hash {build_hash32(params):#010x}, spec hash {params.spec_hash32:#010x})"
            )
        hsh, codes = h.read_params()
        want = [c.code for c in params.coefs.values()]
        bad = 0
        for c, code in zip(params.coefs.values(), codes):
            mark = "" if code == c.code else f"   spec: {c.code}"
            bad += bool(mark)
            print(f"  {c.name:18s} {str(c.fmt):10s} {code:>20d}{mark}")
        same = hsh == build_hash32(params) and codes == want
        print(
            f"board build hash {hsh:#010x}, spec's {build_hash32(params):#010x}: "
            f"{'equal' if same else f'DIFFERENT ({bad} codes)'}"
        )
    return 0 if same else 1


@_run
def cmd_step(args) -> int:
    params = _spec_params(args)
    if args.velocity_rpm is not None:
        mode, code = "velocity", _code(params, "omega_ref", args.velocity_rpm, "--velocity-rpm")
    else:
        mode, code = "position", _code(params, "theta_ref", args.position_turns, "--position-turns")
    with _host(args) as h:
        h.start(mode, code, args.controller)
        print("started")
    return 0


@_run
def cmd_reset(args) -> int:
    with _host(args) as h:
        i = h.reset()
        image = (
            "no image committed"
            if i["image_bank"] == 0xFF
            else (f"image CRC-32 {i['image_crc32']:#010x} from bank {'AB'[i['image_bank']]}")
        )
        print(f"node {i['node']} restarted: firmware {i['fw_major']}.{i['fw_minor']}.{i['fw_patch']}, {image}")
    return 0


@_run
def cmd_stop(args) -> int:
    with _host(args) as h:
        h.stop()
        print("stopped")
    return 0


def _channels(text: str) -> list[str]:
    """The --channels list: known capture channels, each once."""
    chans = [c.strip() for c in text.split(",") if c.strip()]
    bad = [c for c in chans if c not in protocol.PROTO.channels]
    if bad or not chans or len(set(chans)) != len(chans):
        why = f"unknown channel {bad[0]!r}" if bad else "a channel named twice" if chans else "no channel"
        raise InputError("--channels", "", f"{why} (known: {', '.join(protocol.PROTO.channels)})")
    return chans


@_run
def cmd_capture(args) -> int:
    import time

    from hil.host import BoardTimeout, CaptureIncomplete, capture_to_trace

    params = _spec_params(args)
    chans = _channels(args.channels)
    if args.pre >= args.length:
        raise InputError(
            "--pre", "", f"{args.pre} samples before the trigger must be fewer than --length {args.length}"
        )
    output_file(args.out, "--out", (".npz", ".csv"))  # before arming: the read-out must not be lost at the end
    level = _code(params, args.trigger, args.level, "--level")
    step = (
        None
        if args.step_velocity_rpm is None
        else _code(params, "omega_ref", args.step_velocity_rpm, "--step-velocity-rpm")
    )
    if args.read_only and step is not None:
        raise InputError(
            "--read-only",
            "",
            "reads the capture the board holds without arming: --step-velocity-rpm would not run (drop one of them)",
        )
    with _host(args) as h:
        if args.read_only:  # the capture the board holds (e.g. after a failed read-out): wait if armed
            st = h.capture_status()
            if st["state"] in (1, 2):
                st = h.wait_capture(args.wait)
        else:
            ring = h.identify()["ring_words"]  # what only the board can tell, before it is armed
            if args.length * len(chans) > ring:
                raise InputError(
                    "--length",
                    "",
                    f"{args.length} samples x {len(chans)} channels do not fit the "
                    f"board's ring of {ring} words (at most {ring // len(chans)})",
                )
            h.arm(
                chans,
                trigger=args.trigger,
                level_code=level,
                edge=args.edge,
                pre_trigger=args.pre,
                length=args.length,
                decimation=args.decimation,
            )
            if step is not None:
                time.sleep(args.pre * args.decimation / params.spec["rates"]["velocity_loop_hz"] + 0.05)
                h.start("velocity", step, args.controller)
            st = h.wait_capture(args.wait)
        t0 = time.monotonic()
        try:
            cap = h.read_capture(st)
        except CaptureIncomplete as e:  # the board still holds it: say how to get it
            raise BoardTimeout(
                f"capture read-out stopped: no good block for {e.silent_s:.1f} s (--link-loss "
                f"{e.bound_s:g} s) at byte {e.offset} of {e.total} ({e.cause}); the {e.offset} bytes "
                f"read are not saved, the board keeps the whole capture until it is re-armed or "
                f"reset: read it out with `hilkit board capture --read-only --link {args.link} "
                f"--out {args.out}`"
            ) from e
        dt = max(time.monotonic() - t0, 1e-9)
        n, chans = cap.words.shape[0], cap.channels
        tr = capture_to_trace(cap, params, {"link": args.link})
        out = tr.save(args.out)
        print(
            f"captured {n} samples x {len(chans)} channels, {st['n_bytes']} bytes read in {dt:.3f} s "
            f"({st['n_bytes'] / dt / 1e3:.0f} kB/s), CRC-32 {cap.crc32:#010x} ok: wrote {out}"
        )
    return 0


@_run
def cmd_log(args) -> int:
    with _host(args) as h:
        for e in h.read_log():
            print(f"{e['seq']:6d} {e['t_us'] / 1e6:12.6f} s  {e['text']}")
    return 0


def cmd_image(args) -> int:
    """Pack a payload into an image (--target), or check an image: 0 ok, 2 not a usable input."""
    import hil.image

    if args.target is None:  # check an existing image
        given = [
            f for f, v in (("--version", args.version), ("--name", args.name), ("--out", args.out)) if v is not None
        ]
        if given:
            raise InputError(given[0], "", "packs an image: give --target with it")
        try:
            img = hil.image.load(args.file)
        except hil.image.ImageError as e:
            raise InputError(str(e), "", "") from None
        print(f"{args.file}: ok: {img}")
        return 0
    out = output_file(args.out or Path(args.file).with_suffix(".hkimg"), "--out", ())
    try:
        version = hil.image.parse_version("0.0.0" if args.version is None else args.version)
    except ValueError as e:
        raise InputError("--version", "", str(e)) from None
    try:
        payload = Path(args.file).read_bytes()
    except OSError as e:
        raise InputError(args.file, "", f"cannot read the payload: {e.strerror or e}") from None
    if not payload:
        raise InputError(args.file, "", "empty payload")
    try:
        img = hil.image.Image(args.target, version, payload, args.name or "")
        img.header()  # the name's checks
    except ValueError as e:
        raise InputError("--name", "", str(e)) from None
    print(f"wrote {img.save(out)}: {img}")
    return 0


def _flash_failed(args) -> int:
    """The outcome line of a failed bootloader flash and its exit code (3 or 4)."""
    acted = _outcome(args)
    if not acted:
        print("hilkit: board flash: the board did not act: nothing was written to it", file=sys.stderr)
        return 3
    merged = {c for h in args._boards for c in h.outcome}
    what = (
        "flash_commit was sent: the new image may run after the next restart"
        if "flash_commit" in merged
        else "nothing was committed, the board boots the image it had; the same command resumes the session "
        "until the board restarts"
    )
    print(f"{acted}; {what}", file=sys.stderr)
    return EXIT_MAY_HAVE_ACTED


def cmd_flash(args) -> int:

    import hil.flash
    import hil.image
    from hil.host import BoardError, BoardTimeout
    from hil.transport import TransportError

    try:
        img = hil.image.load(args.image)
    except hil.image.ImageError as e:
        print(f"hilkit: board flash: {e}", file=sys.stderr)
        return 2
    ran = []

    def run_tool(cmd, **kw):  # a tool that ran may have programmed the target even if it failed
        import subprocess

        r = subprocess.run(cmd, check=False, **kw)
        ran.append(Path(cmd[0]).name)
        return r

    try:
        bench = hil.flash.load_bench(args.bench) if args.bench else {}
        if bench and hil.flash.vendor_section(bench, img.target):
            cmd = hil.flash.vendor_flash(bench, img, run=run_tool)
            print(f"flashed {img} with: {' '.join(cmd)}")
            return 0
    except hil.flash.BenchError as e:  # the bench file itself: nothing ran
        print(f"hilkit: bench error: {e}", file=sys.stderr)
        return 2
    except hil.flash.FlashError as e:
        print(f"hilkit: board flash: {e}", file=sys.stderr)
        if ran:
            print(
                f"hilkit: board flash: the board may have acted: {ran[0]} ran and failed, the {img.target.upper()} "
                f"may be partly programmed -- check with the vendor tool before the board restarts",
                file=sys.stderr,
            )
            return EXIT_MAY_HAVE_ACTED
        return 3
    if not args.link:
        print(
            f"hilkit: board flash: --bench {args.bench}: no vendor tool for the {img.target}: give --link"
            if args.bench
            else f"hilkit: board flash: give --link (or --bench naming the {img.target}'s vendor tool)",
            file=sys.stderr,
        )
        return 2
    try:
        with _host(args) as h:
            r = hil.flash.flash_with_resume(
                h,
                img,
                progress=hil.flash.progress_line(not args.quiet),
                resumes=args.resumes,
                skip_same=not args.force,
                commit=not args.no_commit,
            )
    except (BoardTimeout, BoardError, TransportError, hil.flash.FlashError) as e:
        print(f"\nhilkit: board flash: {e}", file=sys.stderr)
        return _flash_failed(args)
    for n in r.notes:
        print(n)
    if not r.skipped:
        rate = r.bytes_sent / r.seconds / 1e3 if r.seconds else 0.0
        print(
            f"flashed {img} to bank {'AB'[r.bank]}: {r.blocks_sent}/{r.blocks_total} blocks sent "
            f"({r.resends} re-sent, {r.attempts} attempt(s){', resumed' if r.resumed else ''}) in {r.seconds:.2f} s "
            f"({rate:.0f} kB/s); {'committed, record seq ' + str(r.seq) + ': runs after a reset' if not args.no_commit else 'verified, not committed'}"
        )
    if args.reset and not args.no_commit:
        try:
            with _host(args) as h:
                i = h.reset()
        except (BoardTimeout, BoardError, TransportError) as e:
            print(f"hilkit: board flash: reset: {e}", file=sys.stderr)
            return _flash_failed(args)
        if i["image_crc32"] != img.crc32:
            print(
                f"hilkit: board flash: after its reset the board runs image CRC-32 {i['image_crc32']:#010x}, "
                f"not {img.crc32:#010x}",
                file=sys.stderr,
            )
            return _flash_failed(args)
        print(f"reset: running {img} from bank {'AB'[i['image_bank']]}")
    return 0


def cmd_run(args) -> int:
    """A bench run (:mod:`hil.bench`): exit 0 every limit holds, 1 a limit failed, 2 bad bench
    file (refused before the board is asked to change anything -- at most identify and status
    were read -- and nothing written), 3 link or board error (the board may have acted)."""
    import hil.flash
    from hil.bench import run
    from hil.bench_file import BenchError, load_bench
    from hil.host import BoardError, BoardTimeout
    from hil.transport import TransportError

    try:
        bench = load_bench(args.bench, out=args.out)
        return run(bench, quiet=args.quiet, force_flash=args.force_flash)
    except BenchError as e:
        print(f"hilkit: bench error: {e}", file=sys.stderr)
        return 2
    except (BoardTimeout, BoardError, TransportError, hil.flash.FlashError) as e:
        partial = bench.out.with_name(bench.out.name + ".partial")
        print(
            f"hilkit: board run: {e}"
            + (
                f" (partial output kept in {partial}; the board may have acted before "
                f"the error: check it with hilkit board identify / log)"
                if partial.exists()
                else ""
            ),
            file=sys.stderr,
        )
        return 3


def add_parser(sub) -> None:
    """Add ``hilkit board ...`` to the ``hilkit`` subcommands ``sub``."""
    from hil.host import CONTROLLERS, EDGES

    bp = sub.add_parser(
        "board",
        help="the bench board over RS485/CAN (or an emulated one)",
        description="Talk to a bench board over RS485 (pyserial) or CAN (python-can), "
        "or run an emulated board (the real firmware C, gcc) with a plant.",
    )
    bs = bp.add_subparsers(dest="board_command", required=True, metavar="SUBCOMMAND")

    def spec(p):
        p.add_argument("--spec", metavar="FILE", type=Path, default=None, help="drive spec (default: the paper's)")

    def link(p):
        p.add_argument(
            "--link",
            required=True,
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

    em = bs.add_parser(
        "emulate",
        help="run an emulated board until SIGTERM/Ctrl-C",
        description="The firmware C (protocol, parameters, capture, outer loops) built "
        "with gcc, with a plant, in simulated time: an ideal current loop (fast) "
        "or the bit-true FPGA current loop and the float PMSM (--plant fpga: the "
        "simulator's sil loop, ~20x slower than real time).",
    )
    spec(em)
    em.add_argument("--rs485", metavar="PTY", help="a new pty pair, its slave linked at PTY (or an existing port)")
    em.add_argument(
        "--can", metavar="IFACE:CHANNEL", help="python-can bus, e.g. virtual:hil0, udp_multicast:239.74.163.2"
    )
    em.add_argument(
        "--node", type=Arg(protocol.NODE), default=protocol.PROTO.node_default, help="node address (0..127)"
    )
    em.add_argument("--speed", type=Arg(Real(gt=0, le=1e6)), default=1.0, help="simulated seconds per wall second")
    em.add_argument("--load-nm", type=Arg(Real(ge=-1e3, le=1e3)), default=0.0, help="constant load torque (N m)")
    em.add_argument(
        "--plant",
        choices=sorted(PLANT_TEXT),
        default="ideal",
        help="ideal: iq = iq_ref, exact angle and speed; fpga: the bit-true FPGA and the float plant",
    )
    em.add_argument("--frame-gap-us", type=Arg(Real(ge=0, le=1e6)), default=0.0, help="pause between sent CAN frames")
    em.add_argument(
        "--flash",
        type=Path,
        default=None,
        metavar="FILE",
        help="keep the board's flash (bootloader banks) in FILE across runs",
    )
    em.set_defaults(func=cmd_emulate)

    p = bs.add_parser("identify", help="firmware version and spec hash")
    link(p)
    p.set_defaults(func=cmd_identify)

    p = bs.add_parser("params", help="read (and --write) the coefficient table, compare with the spec")
    link(p)
    spec(p)
    p.add_argument(
        "--write",
        action="store_true",
        help="write the spec's set first (refused unless the board's build hash is the spec's: "
        "a spec differing only in runtime DSP gains is accepted)",
    )
    p.set_defaults(func=cmd_params)

    p = bs.add_parser("step", help="start a step (velocity or position)")
    link(p)
    spec(p)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--velocity-rpm", type=FINITE)
    g.add_argument("--position-turns", type=FINITE)
    p.add_argument("--controller", choices=list(CONTROLLERS), default="rcsmc")
    p.set_defaults(func=cmd_step)

    p = bs.add_parser("stop", help="stop the motion (iq_ref = 0)")
    link(p)
    p.set_defaults(func=cmd_stop)

    p = bs.add_parser(
        "reset", help="restart the board (RAM as at power-on, the newest committed image) and wait until it answers"
    )
    link(p)
    p.set_defaults(func=cmd_reset)

    p = bs.add_parser("capture", help="arm a triggered capture, read it out, save a Trace")
    link(p)
    spec(p)
    p.add_argument(
        "--channels", default="omega,omega_ref,iq_ref", help=f"comma list of {', '.join(protocol.PROTO.channels)}"
    )
    p.add_argument("--trigger", default="omega", choices=list(protocol.PROTO.channels))
    p.add_argument("--level", type=FINITE, default=0.0, help="trigger level in the channel's unit")
    p.add_argument("--edge", choices=list(EDGES), default="rising")
    p.add_argument("--pre", type=Arg(Int(ge=0, le=2**31)), default=100, help="samples before the trigger")
    p.add_argument("--length", type=Arg(Int(ge=2, le=2**31)), default=1000, help="samples in all")
    p.add_argument("--decimation", type=Arg(Int(ge=1, le=0xFFFF)), default=1)
    p.add_argument("--wait", type=TIMEOUT, default=10.0, help="seconds to wait for the trigger")
    p.add_argument("--step-velocity-rpm", type=FINITE, default=None, help="start a velocity step once armed")
    p.add_argument("--controller", choices=list(CONTROLLERS), default="rcsmc")
    p.add_argument("--out", type=Path, default=Path("capture.npz"), help=".npz or .csv")
    from hil.host import LINK_LOSS_S

    p.add_argument(
        "--link-loss",
        type=LINK_LOSS,
        default=LINK_LOSS_S,
        metavar="S",
        help="seconds the link may stay silent or down during the read-out: it reopens the link and "
        "resumes from the last good block until then (default %(default)g)",
    )
    p.add_argument(
        "--read-only",
        action="store_true",
        help="read out the capture the board holds (waiting while it is armed) without arming one, "
        "e.g. after a failed read-out; the arming options are not used",
    )
    p.set_defaults(func=cmd_capture)

    p = bs.add_parser("log", help="the board's event log")
    link(p)
    p.set_defaults(func=cmd_log)

    p = bs.add_parser("image", help="pack a payload into a hilkit image (or check an image)")
    p.add_argument("file", type=Path, help="payload (with --target) or an image to check")
    p.add_argument("--target", choices=["dsp", "fpga"], default=None)
    p.add_argument("--version", default=None, help="MAJOR.MINOR.PATCH (default 0.0.0)")
    p.add_argument("--name", default=None, help="ASCII, at most 32 bytes")
    p.add_argument("--out", type=Path, default=None)
    p.set_defaults(func=cmd_image)

    p = bs.add_parser(
        "flash",
        help="flash an image: bootloader over --link, or the bench file's vendor tool",
        description="Block bootloader over the link (resumable, verified, atomic commit), or "
        "UniFlash/DSLite, quartus_pgm, openFPGALoader when a bench file names one.",
    )
    p.add_argument("image", type=Path)
    p.add_argument(
        "--link",
        default=None,
        metavar="KIND:CHANNEL",
        type=LINK,
        help="rs485:PORT or can:INTERFACE:CHANNEL (bootloader)",
    )
    p.add_argument("--node", type=Arg(protocol.NODE), default=protocol.PROTO.node_default)
    p.add_argument("--timeout", type=TIMEOUT, default=protocol.PROTO.timeout_s)
    p.add_argument("--retries", type=RETRIES, default=protocol.PROTO.retries)
    p.add_argument("--baudrate", type=BAUD, default=115200)
    p.add_argument("--rs485-mode", choices=["auto", "on", "off"], default="auto")
    p.add_argument("--bench", type=Path, default=None, help="bench file with [flash.dsp] / [flash.fpga] tools")
    p.add_argument(
        "--resumes",
        type=RETRIES,
        default=3,
        help="separate link losses ridden out (each up to --link-loss s) before giving up",
    )
    p.add_argument("--force", action="store_true", help="flash even if the board runs this image")
    p.add_argument("--no-commit", action="store_true", help="stage and verify only")
    p.add_argument("--reset", action="store_true", help="restart the board into the committed image (reset command)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument(
        "--link-loss",
        type=LINK_LOSS,
        default=LINK_LOSS_S,
        metavar="S",
        help="seconds the link may stay silent or down: it reopens the link and resumes the session "
        "until then, for each of --resumes losses (default %(default)g)",
    )
    p.set_defaults(func=cmd_flash)

    p = bs.add_parser(
        "run",
        help="a bench run from a bench file: flash, parameters, step, capture, compare, limits",
        description="Flash the image (skipped when the board has it), write and check the parameter "
        "set, run the step, read the capture out, simulate the step with the bit-true "
        "model and compare; traces, bus log and report in the output folder.",
    )
    p.add_argument("bench", type=Path, help="bench file (TOML; see hil/README.md)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: the bench file's bench.out)")
    p.add_argument("--force-flash", action="store_true", help="flash even if the board has this image")
    p.add_argument("--quiet", action="store_true", help="the summary only")
    p.set_defaults(func=cmd_run)
