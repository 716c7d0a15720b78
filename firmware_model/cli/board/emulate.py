"""``hilkit board emulate``: the firmware C built with gcc, with a plant, on a pty and/or a
python-can bus, until SIGTERM or Ctrl-C; ``--target qemu-m3``: the firmware built for a
Cortex-M3 and run under QEMU (hil/qemu_m3.py), RS485 on a TCP socket."""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

from firmware_model.inputs import Arg, InputError, Real, output_file
from hil import protocol
from hil.transport import Link

from ._common import spec_option, spec_params

PLANT_TEXT = {"ideal": "ideal current loop", "fpga": "bit-true FPGA current loop + float PMSM"}
ARM_TEXT = "the arm: six drives coupled through its dynamics behind the bit-true FPGAs (the compiled sil loop), braked while an axis is off"


def _qemu_rs485(value: str | None) -> int:
    """--rs485 of the qemu-m3 board: ``socket`` (a free port), ``PORT`` or
    ``socket://127.0.0.1:PORT``."""
    if value == "socket":
        return 0
    if value is not None and value.isdigit():
        value = f"socket://127.0.0.1:{value}"
    host, _, port = (value or "").removeprefix("socket://").rpartition(":")
    if not (value or "").startswith("socket://") or host not in ("127.0.0.1", "localhost") or not port.isdigit():
        raise InputError(
            "--rs485",
            "",
            f"{value!r}: the qemu-m3 board listens on a TCP socket: give socket, PORT or socket://127.0.0.1:PORT",
        )
    if not 1 <= int(port) <= 65535:
        raise InputError("--rs485", "", f"{value!r}: port must be 1..65535")
    return int(port)


def cmd_emulate_qemu(args) -> int:
    """``--target qemu-m3``: QEMU running the firmware image built for the board."""
    from hil import qemu_m3
    from hil.emulator import FlashFileError

    refused = [
        ("--can", args.can is not None, "QEMU's Cortex-M machines have no CAN controller: CAN stays on --target gcc"),
        ("--plant", args.plant != "ideal", "the image carries the ideal-current plant only"),
        ("--load-nm", args.load_nm != 0.0, "the image's plant has no load torque"),
        ("--speed", args.speed != 1.0, "QEMU runs the board in real time"),
        ("--node", args.node != protocol.PROTO.node_default, "the image answers the default node"),
        ("--frame-gap-us", args.frame_gap_us != 0.0, "no CAN on this target"),
    ]
    for opt, bad, why in refused:
        if bad:
            raise InputError(opt, "", f"not with --target qemu-m3: {why}")
    port = _qemu_rs485(args.rs485)
    if port and not qemu_m3.port_free(port):
        raise InputError("--rs485", "", f"{args.rs485}: 127.0.0.1:{port} is in use")
    params = spec_params(args)
    tmp = None
    if args.flash is None:
        import tempfile

        tmp = tempfile.TemporaryDirectory(prefix="hilkit-qemu-")
        flash_path = Path(tmp.name) / "flash.bin"
    else:
        flash_path = args.flash
    try:
        qemu_m3.require_tools()
        b = qemu_m3.build(params)
    except qemu_m3.ToolMissing as e:
        print(f"hilkit: board emulate: {e}", file=sys.stderr)
        return 3
    try:
        q = qemu_m3.QemuBoard(b, flash_path, port=port)
    except FlashFileError as e:
        raise InputError("--flash", "", str(e)) from None
    except qemu_m3.QemuBoardError as e:
        print(f"hilkit: board emulate: {e}", file=sys.stderr)
        return 3
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    print(
        f"ready: qemu-m3 board ({qemu_m3.QEMU} -M {qemu_m3.MACHINE}, pid {q.proc.pid if q.proc else '?'}) node "
        f"{args.node}, spec hash {params.spec_hash32:#010x}, rs485={q.url}, flash {flash_path}"
        f"{' (temporary)' if tmp else ''} (ideal current loop plant, in the image)",
        flush=True,
    )
    rc = 0
    try:
        while not stop and q.proc is not None and q.proc.poll() is None:
            time.sleep(0.2)
        if not stop:
            print(
                f"hilkit: board emulate: {qemu_m3.QEMU} exited ({q.proc.returncode if q.proc else '?'})",
                file=sys.stderr,
            )
            rc = 3
    except KeyboardInterrupt:
        pass
    finally:
        q.close()
        if tmp is not None:
            tmp.cleanup()
    return rc


def cmd_emulate(args) -> int:
    import serial

    if args.target == "qemu-m3":
        return cmd_emulate_qemu(args)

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
    from firmware_model.spec.schema import SpecError
    from hil.arm_board import arm_board, system_of

    try:
        system = system_of(args.spec)
    except SpecError as e:
        raise InputError("--spec", "", str(e)) from None
    if system is not None:
        for opt, bad in (("--plant", args.plant != "ideal"), ("--load-nm", args.load_nm != 0.0)):
            if bad:
                raise InputError(opt, "", f"not with a system spec ({args.spec}): the arm is the plant")
        from firmware_model.build.axes import system_build

        params = system_build(system).axes[0]
    else:
        params = spec_params(args)
    flash = None
    if args.flash is not None:  # the board's flash in a file, written through: it survives a kill
        from hil.emulator import FlashFile, FlashFileError, firmware_lib

        try:
            flash = FlashFile(args.flash, firmware_lib(params=params).mc_fw_emu_flash_bytes())
        except FlashFileError as e:
            raise InputError("--flash", "", str(e)) from None
    xcp_base, xcp_epk, xcp_where = 0, None, "offsets into mc_fw_t"
    if args.can or args.rs485:  # XCP (CAN, SxI) at the addresses of the A2L hilkit a2l writes from the spec's image
        from firmware_model.sim.firmware import (
            BOARD_SYMBOL,
            EPK_SYMBOL,
            axes_board_image,
            board_image,
            board_symbol_address,
        )

        image = board_image(params) if system is None else axes_board_image(system_build(system))
        xcp_base, xcp_epk = board_symbol_address(image), board_symbol_address(image, EPK_SYMBOL)
        xcp_where = f"{BOARD_SYMBOL} at 0x{xcp_base:X}, EPK at 0x{xcp_epk:X} as in hilkit a2l"
    if system is not None:
        board = arm_board(system, node=args.node, flash=flash, xcp_base=xcp_base, xcp_epk=xcp_epk)
        plant_text = f"{system.axes} axes of {Path(system.path).name}; {ARM_TEXT}"
    else:
        board = EmulatedBoard(
            params,
            node=args.node,
            load_nm=args.load_nm,
            flash=flash,
            plant=args.plant,
            xcp_base=xcp_base,
            xcp_epk=xcp_epk,
        )
        plant_text = PLANT_TEXT[args.plant]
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
    if links:  # the RS485 link: the bench protocol and XCP on SxI, frame by frame
        where.append(f"with XCP on SxI ({xcp_where})")
    if args.can:
        iface, _, chan = args.can.partition(":")
        links.append(CanLink(iface, chan, frame_gap_s=args.frame_gap_us * 1e-6))
        where.append(f"can={args.can} ids 0x{0x600 + args.node:03X}/0x{0x580 + args.node:03X}")
        xcp = protocol.PROTO.xcp
        where.append(
            f"XCP 0x{xcp['can_id_master_base'] + args.node:03X}/0x{xcp['can_id_slave_base'] + args.node:03X} "
            f"({xcp_where})"
        )
    # the links are polled every 5 ms of board time (the arm's compiled loop runs those 50
    # periods in one call per position period, ~4x faster than real time)
    bt = BoardThread(board, links, speed=args.speed, max_chunk_s=0.005)
    signal.signal(signal.SIGTERM, lambda *_: bt.stop.set())
    print(
        f"ready: emulated board node {args.node}, spec hash {params.spec_hash32:#010x}, "
        f"{' '.join(where)} ({plant_text} plant)",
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


def add(bs) -> None:
    em = bs.add_parser(
        "emulate",
        help="run an emulated board until SIGTERM/Ctrl-C",
        description="The firmware C (protocol, parameters, capture, outer loops) built "
        "with gcc, with a plant, in simulated time: an ideal current loop (fast) "
        "or the bit-true FPGA current loop and the float PMSM (--plant fpga: the "
        "simulator's sil loop, ~20x slower than real time).  --target qemu-m3: the same "
        "firmware as Cortex-M3 machine code under QEMU (mps2-an385), the ideal-current "
        "plant inside the image, RS485 on a TCP socket; no CAN.  --spec of a system spec "
        "(e.g. paper_manipulator.toml): the firmware of its axes (its build) with the arm as "
        "its plant (the simulator's sil manipulator loop, its joints braked while an axis is off).",
    )
    spec_option(em)
    em.add_argument(
        "--target",
        choices=["gcc", "qemu-m3"],
        default="gcc",
        help="gcc: the firmware built for this host (default); qemu-m3: built for a Cortex-M3, run under QEMU",
    )
    em.add_argument(
        "--rs485",
        metavar="PTY",
        help="a new pty pair, its slave linked at PTY (or an existing port); qemu-m3: socket (a free "
        "port, printed), PORT or socket://127.0.0.1:PORT",
    )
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
        help="keep the board's flash (bootloader banks) in FILE across runs (qemu-m3: a 16 MiB file)",
    )
    em.set_defaults(func=cmd_emulate)
