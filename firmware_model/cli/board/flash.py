"""``hilkit board image | flash``: pack or check a hilkit image, and flash it through the
bootloader over the link or with the bench file's vendor tool."""

from __future__ import annotations

import sys
from pathlib import Path

from firmware_model.inputs import Arg, InputError, Int, output_file

from ._common import (
    EXIT_MAY_HAVE_ACTED,
    RETRIES,
    link_loss_option,
    link_options,
    open_board,
    outcome_line,
    protocol_options,
    spec_option,
    spec_params,
)

#: hil.image.TARGETS (not imported at parse time: the CLI loads hil lazily)
TARGET_CHOICES = ("dsp", "fpga", "qemu-m3")


def _build_image(args) -> int:
    """``--target qemu-m3`` without a payload: the firmware built for the board (cached)."""
    import hil.image
    from hil import qemu_m3

    out = output_file(args.out or Path(f"mc_fw-{qemu_m3.TARGET}.hkimg"), "--out", ())
    if args.version is not None:
        try:
            hil.image.parse_version(args.version)
        except ValueError as e:
            raise InputError("--version", "", str(e)) from None
    if args.name is not None and (not args.name.isascii() or len(args.name) > 32):
        raise InputError("--name", "", f"{args.name!r}: ASCII, at most 32 bytes")
    params = spec_params(args)
    try:
        b = qemu_m3.build(params, opt=f"-{args.opt}", ring_words=args.ring_words)
    except qemu_m3.ToolMissing as e:
        print(f"hilkit: board image: {e}", file=sys.stderr)
        return 3
    img = qemu_m3.image(b, args.version, args.name)
    sz = qemu_m3.sizes(b.app_elf)
    print(
        f"wrote {img.save(out)}: {img} (built {b.app_elf.name} -{args.opt}: text {sz['text']} B, "
        f"data {sz['data']} B, bss {sz['bss']} B; boot stage {b.boot_elf.name})"
    )
    return 0


def _image_defaults(args) -> int:
    args.opt_given = args.opt
    args.opt = args.opt or "O2"
    return cmd_image(args)


def cmd_image(args) -> int:
    """Pack a payload into an image (--target), check an image, or build the qemu-m3 board's
    image (--target qemu-m3, no payload): 0 ok, 2 not a usable input."""
    import hil.image

    building = args.file is None and args.target == "qemu-m3"
    for opt, v in (("--ring-words", args.ring_words), ("--opt", args.opt_given), ("--spec", args.spec)):
        if v is not None and not building:
            raise InputError(opt, "", "builds the qemu-m3 image: give --target qemu-m3 and no payload")
    if building:
        return _build_image(args)
    if args.file is None:
        raise InputError("file", "", "give a payload (with --target) or an image to check")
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
    acted = outcome_line(args)
    if not acted:
        print("hilkit: board flash: the board did not act: nothing was written to it", file=sys.stderr)
        return 3
    merged = {c for h in args._boards for c in h.outcome}
    what = (
        "flash_commit was sent: the new image may run after the next restart"
        if "flash_commit" in merged
        else "PROGRAM_RESET was sent: the board may have committed the new image and restarted into it"
        if "xcp program_reset" in merged
        else "nothing was committed, the board boots the image it had; the same command resumes the session "
        "until the board restarts"
    )
    print(f"{acted}; {what}", file=sys.stderr)
    return EXIT_MAY_HAVE_ACTED


def _flash_xcp(args, img) -> int:
    """``--protocol xcp``: skip when the board runs the image (identify, the bench protocol's),
    else XCP PGM through pyxcp (hil.xcp_flash: the bootloader's own commands behind XCP's), then
    identify once the board has restarted into the new bank."""
    import hil.flash
    from hil.host import BoardError, BoardTimeout
    from hil.transport import TransportError
    from hil.xcp_flash import flash_xcp
    from hil.xcp_host import EpkMismatch, XcpBoard, XcpRefused, XcpTimeout

    from .session import read_a2l

    text, _ = read_a2l(args)  # a bad A2L: one line, exit 2, before anything is sent
    vars(args).setdefault("_boards", [])
    try:
        with open_board(args) as h:
            ident = h.identify()
        if not args.force and hil.flash.runs_image(ident, img):
            print(hil.flash.skipped_note(ident, img))
            return 0
        with XcpBoard(args.link, text, node=args.node, timeout=args.timeout) as xb:
            args._boards.append(xb)
            r = flash_xcp(xb, img, progress=hil.flash.progress_line(not args.quiet), commit=not args.no_commit)
    except EpkMismatch as e:
        print(f"hilkit: board flash: {e}", file=sys.stderr)
        return 1
    except (XcpRefused, XcpTimeout, BoardTimeout, BoardError, TransportError, hil.flash.FlashError) as e:
        print(f"\nhilkit: board flash: {e}", file=sys.stderr)
        return _flash_failed(args)
    for n in r.notes:
        print(n)
    rate = r.bytes_sent / r.seconds / 1e3 if r.seconds else 0.0
    print(
        f"flashed {img} to bank {'AB'[r.bank]} by XCP PGM: {r.bytes_sent} bytes in {r.blocks_sent} blocks in "
        f"{r.seconds:.2f} s ({rate:.0f} kB/s); "
        + ("verified, not committed (no PROGRAM_RESET)" if args.no_commit else "committed by PROGRAM_RESET")
    )
    if args.no_commit:
        return 0
    try:
        with open_board(args) as h:  # the board restarted: its retries ride out the restart
            i = h.identify()
    except (BoardTimeout, BoardError, TransportError) as e:
        print(f"hilkit: board flash: after PROGRAM_RESET: {e}", file=sys.stderr)
        return _flash_failed(args)
    if i["image_crc32"] != img.crc32 or i["image_bank"] != r.bank:
        print(
            f"hilkit: board flash: after PROGRAM_RESET the board runs image CRC-32 {i['image_crc32']:#010x} "
            f"from bank {i['image_bank']}, not {img.crc32:#010x} from {'AB'[r.bank]}",
            file=sys.stderr,
        )
        return _flash_failed(args)
    print(f"reset: running {img} from bank {'AB'[i['image_bank']]}")
    return 0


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
    if args.protocol == "xcp" and args.bench:
        raise InputError(
            "--protocol", "", "xcp flashes through the board's bootloader: not with --bench's vendor tools"
        )
    if args.a2l is not None and args.protocol != "xcp":
        raise InputError("--a2l", "", "the board's A2L is for --protocol xcp")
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
    if args.protocol == "xcp":
        return _flash_xcp(args, img)
    try:
        with open_board(args) as h:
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
            with open_board(args) as h:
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


def add(bs) -> None:
    p = bs.add_parser(
        "image",
        help="pack a payload into a hilkit image, check one, or build the qemu-m3 board's",
        description="With a payload and --target: pack it.  With an image alone: check it.  "
        "With --target qemu-m3 and no payload: build the firmware for the Cortex-M3 board under "
        "QEMU (arm-none-eabi-gcc, cached by source hash) and write its image.",
    )
    p.add_argument("file", type=Path, nargs="?", default=None, help="payload (with --target) or an image to check")
    p.add_argument("--target", choices=sorted(TARGET_CHOICES), default=None)
    p.add_argument("--opt", choices=["O2", "Os"], default=None, help="qemu-m3 build: -O2 (default) or -Os")
    p.add_argument(
        "--ring-words",
        type=Arg(Int(ge=256, le=262144)),
        default=None,
        help="qemu-m3 build: capture ring, 32-bit words (default the firmware's 16384)",
    )
    spec_option(p)
    p.add_argument("--version", default=None, help="MAJOR.MINOR.PATCH (default 0.0.0)")
    p.add_argument("--name", default=None, help="ASCII, at most 32 bytes")
    p.add_argument("--out", type=Path, default=None)
    p.set_defaults(func=_image_defaults)

    p = bs.add_parser(
        "flash",
        help="flash an image: bootloader over --link, or the bench file's vendor tool",
        description="Block bootloader over the link (resumable, verified, atomic commit), or "
        "UniFlash/DSLite, quartus_pgm, openFPGALoader when a bench file names one.",
    )
    p.add_argument("image", type=Path)
    link_options(p, required=False)  # the bootloader's link; a vendor tool of --bench needs none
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
    protocol_options(
        p,
        "bench: the bootloader's own commands (default); xcp: XCP PGM through pyxcp (SxI on rs485:, "
        "XCP on CAN on can:), the A2L's EPK checked first; PROGRAM_RESET commits and restarts the board",
    )
    link_loss_option(
        p,
        "seconds the link may stay silent or down: it reopens the link and resumes the session "
        "until then, for each of --resumes losses (default %(default)g)",
    )
    p.set_defaults(func=cmd_flash)
