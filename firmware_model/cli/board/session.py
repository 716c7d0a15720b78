"""``hilkit board identify | params | step | stop | reset | capture | log``: one session with
the board over the link per command."""

from __future__ import annotations

from pathlib import Path

from firmware_model.build import build_hash32
from firmware_model.inputs import Arg, InputError, Int, output_file
from hil import protocol

from ._common import (
    FINITE,
    TIMEOUT,
    board_command,
    link_loss_option,
    link_options,
    open_board,
    option_code,
    protocol_options,
    spec_option,
    spec_params,
)


@board_command
def cmd_identify(args) -> int:
    with open_board(args) as h:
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


def _board_axis(h, axis: int) -> int:
    """``--axis`` checked against the board's axes (identify) before anything is sent to it."""
    n = h.identify()["n_axes"]
    if axis >= n:
        raise InputError("--axis", "", f"{axis}: the board has {n} axes (0..{n - 1})")
    return axis


def read_a2l(args) -> tuple[str, dict]:
    """``--a2l``'s text and its CHARACTERISTICs (hil.a2l.calibrations), or the refusal naming it."""
    from hil import a2l

    if args.a2l is None:
        raise InputError("--a2l", "", "--protocol xcp resolves the parameters' names through the board's A2L: give it")
    try:
        text = args.a2l.read_text()
        cal = a2l.calibrations(text)
        a2l.mod_par_epk(text)
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise InputError("--a2l", "", f"{args.a2l}: {e}") from None
    return text, cal


def xcp_name(cal: dict, name: str, axis: int) -> str | None:
    """The A2L's name of coefficient ``name`` of ``axis``: NAME_axisK in an A2L of several axes,
    NAME (axis 0) in one of one axis; None when the A2L has neither."""
    for n in (f"{name}_axis{axis}", name if axis == 0 else None):
        if n in cal:
            return n
    return None


def _xcp_sets(args, cal: dict, params) -> list[tuple[str, int]]:
    """``--set NAME=VALUE`` as (A2L name, code), every one checked against the A2L (a runtime
    CHARACTERISTIC of the axis, the value inside its limits) before anything is sent."""
    import math

    out = []
    for item in args.set or []:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise InputError("--set", "", f"{item!r}: expected NAME=VALUE")
        if name not in params.coefs:
            raise InputError("--set", "", f"{name!r}: not a coefficient (known: {', '.join(params.coefs)})")
        a2l_name = xcp_name(cal, name, args.axis)
        if a2l_name is None:
            raise InputError("--set", "", f"{name}: the A2L {args.a2l} has no CHARACTERISTIC of axis {args.axis}")
        c = cal[a2l_name]
        try:
            value = float(text)
        except ValueError:
            raise InputError("--set", "", f"{item!r}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise InputError("--set", "", f"{item!r}: not finite")
        if c.read_only:
            raise InputError("--set", "", f"{a2l_name} is READ_ONLY in the A2L (fixed by the build)")
        if not c.lower <= value <= c.upper:
            raise InputError("--set", "", f"{item!r}: outside {a2l_name}'s limits {c.lower} .. {c.upper} {c.unit}")
        code = math.floor((value - c.offset) / c.factor + 0.5)  # the nearest code, half up
        out.append((a2l_name, min(max(code, c.code_range()[0]), c.code_range()[1])))
    return out


def _cmd_params_xcp(args, params) -> int:
    """``params --protocol xcp``: read (and --write / --set) the table through pyxcp by the A2L's
    names; the spec's runtime coefficients are what --write calibrates (the FPGA's are READ_ONLY)."""
    from hil.xcp_host import XcpBoard

    text, cal = read_a2l(args)
    found = {n: xcp_name(cal, n, args.axis) for n in params.coefs}
    names = {n: a for n, a in found.items() if a is not None}
    missing = [n for n in found if n not in names]
    if missing:
        raise InputError("--a2l", "", f"{args.a2l}: no CHARACTERISTIC of axis {args.axis} for {', '.join(missing)}")
    sets = _xcp_sets(args, cal, params)
    with XcpBoard(args.link, text, node=args.node, timeout=args.timeout) as xb:
        vars(args)["_boards"].append(xb)
        if args.write:
            wrote = 0
            for c in params.coefs.values():
                if c.runtime and xb.read(names[c.name]) != c.code:
                    xb.write(names[c.name], c.code)
                    wrote += 1
            print(f"wrote {wrote} parameters by XCP (the spec's runtime coefficients that differed)")
        for a2l_name, code in sets:
            xb.write(a2l_name, code)
            print(
                f"set {a2l_name} = {code * cal[a2l_name].factor + cal[a2l_name].offset:g} {cal[a2l_name].unit} (code {code})"
            )
        codes = [xb.read(names[n]) for n in params.coefs]
        print(f"board EPK {xb.epk!r} (the A2L's), over XCP on {xb.transport.upper()}")
    return _params_report(params, codes, None)


def _params_report(params, codes: list[int], hsh: int | None) -> int:
    """Each code beside the spec's; 0 when all equal (and the build hash, when read)."""
    want = [c.code for c in params.coefs.values()]
    bad = 0
    for c, code in zip(params.coefs.values(), codes):
        mark = "" if code == c.code else f"   spec: {c.code}"
        bad += bool(mark)
        print(f"  {c.name:18s} {str(c.fmt):10s} {code:>20d}{mark}")
    same = codes == want and (hsh is None or hsh == build_hash32(params))
    if hsh is None:
        print(f"board table and spec: {'equal' if same else f'DIFFERENT ({bad} codes)'}")
    else:
        print(
            f"board build hash {hsh:#010x}, spec's {build_hash32(params):#010x}: "
            f"{'equal' if same else f'DIFFERENT ({bad} codes)'}"
        )
    return 0 if same else 1


@board_command
def cmd_params(args) -> int:
    params = spec_params(args, args.axis)
    if args.protocol == "xcp":
        return _cmd_params_xcp(args, params)
    for opt, given in (("--set", args.set), ("--a2l", args.a2l)):
        if given:
            raise InputError(opt, "", "names parameters through the A2L: with --protocol xcp only")
    with open_board(args) as h:
        axis = _board_axis(h, args.axis)
        if args.write:
            n = h.write_param_set(params, axis=axis)
            print(
                f"wrote {n} parameters (build hash {build_hash32(params):#010x}, spec hash {params.spec_hash32:#010x})"
            )
        hsh, codes = h.read_params(axis=axis)
    return _params_report(params, codes, hsh)


@board_command
def cmd_step(args) -> int:
    params = spec_params(args)
    if args.velocity_rpm is not None:
        mode, code = "velocity", option_code(params, "omega_ref", args.velocity_rpm, "--velocity-rpm")
    else:
        mode, code = "position", option_code(params, "theta_ref", args.position_turns, "--position-turns")
    with open_board(args) as h:
        h.start(mode, code, args.controller, axis=_board_axis(h, args.axis))
        print("started")
    return 0


@board_command
def cmd_reset(args) -> int:
    with open_board(args) as h:
        i = h.reset()
        image = (
            "no image committed"
            if i["image_bank"] == 0xFF
            else (f"image CRC-32 {i['image_crc32']:#010x} from bank {'AB'[i['image_bank']]}")
        )
        print(f"node {i['node']} restarted: firmware {i['fw_major']}.{i['fw_minor']}.{i['fw_patch']}, {image}")
    return 0


@board_command
def cmd_stop(args) -> int:
    with open_board(args) as h:
        h.stop(axis=_board_axis(h, args.axis))
        print("stopped")
    return 0


def _channels(text: str) -> list[str]:
    """The --channels list: known capture channels (NAME or NAME@AXIS), each once."""
    chans = [c.strip() for c in text.split(",") if c.strip()]
    bad = [c for c in chans if not _known(c)]
    if bad or not chans or len(set(chans)) != len(chans):
        why = f"unknown channel {bad[0]!r}" if bad else "a channel named twice" if chans else "no channel"
        raise InputError(
            "--channels", "", f"{why} (known: {', '.join(protocol.PROTO.channels)}, each as NAME@AXIS too)"
        )
    return chans


def _known(name: str) -> bool:
    try:
        protocol.channel_axis(name)
    except KeyError:
        return False
    return True


@board_command
def cmd_capture(args) -> int:
    import time

    from hil.host import BoardTimeout, CaptureIncomplete, capture_to_trace

    params = spec_params(args)
    chans = _channels(args.channels)
    if args.pre >= args.length:
        raise InputError(
            "--pre", "", f"{args.pre} samples before the trigger must be fewer than --length {args.length}"
        )
    output_file(args.out, "--out", (".npz", ".csv", ".mf4"))  # before arming: the read-out must not be lost at the end
    level = option_code(params, args.trigger, args.level, "--level")
    step = (
        None
        if args.step_velocity_rpm is None
        else option_code(params, "omega_ref", args.step_velocity_rpm, "--step-velocity-rpm")
    )
    if args.read_only and step is not None:
        raise InputError(
            "--read-only",
            "",
            "reads the capture the board holds without arming: --step-velocity-rpm would not run (drop one of them)",
        )
    with open_board(args) as h:
        if args.read_only:  # the capture the board holds (e.g. after a failed read-out): wait if armed
            st = h.capture_status()
            if st["state"] in (1, 2):
                st = h.wait_capture(args.wait)
        else:
            ident = h.identify()  # what only the board can tell, before it is armed
            ring = ident["ring_words"]
            for opt, c in [("--channels", c) for c in chans] + [("--trigger", args.trigger)]:
                if protocol.channel_axis(c)[1] >= ident["n_axes"]:
                    raise InputError(opt, "", f"{c}: the board has {ident['n_axes']} axes (0..{ident['n_axes'] - 1})")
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


@board_command
def cmd_log(args) -> int:
    with open_board(args) as h:
        for e in h.read_log():
            print(f"{e['seq']:6d} {e['t_us'] / 1e6:12.6f} s  {e['text']}")
    return 0


def axis_option(p) -> None:
    p.add_argument(
        "--axis", type=Arg(Int(ge=0, le=255)), default=0, help="the axis (0 .. the board's axes - 1; default 0)"
    )


def add(bs) -> None:
    from hil.host import CONTROLLERS, EDGES

    p = bs.add_parser("identify", help="firmware version and spec hash")
    link_options(p)
    p.set_defaults(func=cmd_identify)

    p = bs.add_parser("params", help="read (and --write) the coefficient table, compare with the spec")
    link_options(p)
    spec_option(p)
    p.add_argument(
        "--write",
        action="store_true",
        help="write the spec's set first (refused unless the board's build hash is the spec's: "
        "a spec differing only in runtime DSP gains is accepted)",
    )
    axis_option(p)
    protocol_options(
        p,
        "bench: the board's own protocol (default); xcp: pyxcp as the XCP master (SxI on rs485:, "
        "XCP on CAN on can:), every name through --a2l, the A2L's EPK checked against the board's",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="calibrate one coefficient to VALUE (its A2L unit) by XCP DOWNLOAD (--protocol xcp; repeatable)",
    )
    p.set_defaults(func=cmd_params)

    p = bs.add_parser("step", help="start a step (velocity or position)")
    link_options(p)
    spec_option(p)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--velocity-rpm", type=FINITE)
    g.add_argument("--position-turns", type=FINITE)
    p.add_argument("--controller", choices=list(CONTROLLERS), default="rcsmc")
    axis_option(p)
    p.set_defaults(func=cmd_step)

    p = bs.add_parser("stop", help="stop the motion (iq_ref = 0)")
    link_options(p)
    axis_option(p)
    p.set_defaults(func=cmd_stop)

    p = bs.add_parser(
        "reset", help="restart the board (RAM as at power-on, the newest committed image) and wait until it answers"
    )
    link_options(p)
    p.set_defaults(func=cmd_reset)

    p = bs.add_parser("capture", help="arm a triggered capture, read it out, save a Trace")
    link_options(p)
    spec_option(p)
    p.add_argument(
        "--channels",
        default="omega,omega_ref,iq_ref",
        help=f"comma list of {', '.join(protocol.PROTO.channels)} (axis 0's; NAME@AXIS: that axis's)",
    )
    p.add_argument("--trigger", type=Arg(protocol.CHANNEL), default="omega", help="a channel (NAME or NAME@AXIS)")
    p.add_argument("--level", type=FINITE, default=0.0, help="trigger level in the channel's unit")
    p.add_argument("--edge", choices=list(EDGES), default="rising")
    p.add_argument("--pre", type=Arg(Int(ge=0, le=2**31)), default=100, help="samples before the trigger")
    p.add_argument("--length", type=Arg(Int(ge=2, le=2**31)), default=1000, help="samples in all")
    p.add_argument("--decimation", type=Arg(Int(ge=1, le=0xFFFF)), default=1)
    p.add_argument("--wait", type=TIMEOUT, default=10.0, help="seconds to wait for the trigger")
    p.add_argument("--step-velocity-rpm", type=FINITE, default=None, help="start a velocity step once armed")
    p.add_argument("--controller", choices=list(CONTROLLERS), default="rcsmc")
    p.add_argument("--out", type=Path, default=Path("capture.npz"), help=".npz, .csv or .mf4 (ASAM MDF 4)")
    link_loss_option(
        p,
        "seconds the link may stay silent or down during the read-out: it reopens the link and "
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
    link_options(p)
    p.set_defaults(func=cmd_log)
