"""``hilkit board ...``: the bench harness from the command line.

    hilkit board emulate --rs485 /tmp/hil-rs485 --can virtual:hil0     # an emulated board
    hilkit board identify --link rs485:/tmp/hil-rs485
    hilkit board params --link rs485:/tmp/hil-rs485 [--write]
    hilkit board step --link can:udp_multicast:239.74.163.2 --velocity-rpm 300
    hilkit board capture --link rs485:/tmp/hil-rs485 --channels omega,iq_ref --trigger omega \\
        --level 50 --pre 200 --length 2000 --step-velocity-rpm 300 --out cap.npz
    hilkit board log --link rs485:/tmp/hil-rs485
    hilkit board params --link rs485:/tmp/hil-rs485 --protocol xcp --a2l board.a2l --set pos_kp=1.5
    hilkit board daq --link rs485:/tmp/hil-rs485 --a2l board.a2l --signals omega,iq_ref --out daq.mf4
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

from . import daq, emulate, flash, run, session

#: the modules of the subcommands, in --help order
COMMANDS = (emulate, session, daq, flash, run)


def add_parser(sub) -> None:
    """Add ``hilkit board ...`` to the ``hilkit`` subcommands ``sub``."""
    bp = sub.add_parser(
        "board",
        help="the bench board over RS485/CAN (or an emulated one)",
        description="Talk to a bench board over RS485 (pyserial) or CAN (python-can), "
        "or run an emulated board (the real firmware C, gcc) with a plant.",
    )
    bs = bp.add_subparsers(dest="board_command", required=True, metavar="SUBCOMMAND")
    for module in COMMANDS:
        module.add(bs)
