"""End to end against an emulated board (the real firmware C, gcc) over a pty pair:
identify, check the parameter table against the spec, arm a triggered capture, start a
300 rpm velocity step, read the capture out and save it as a Trace.

    python examples/hil_capture.py [OUT.npz]

Against a bench board, replace the emulated board and the pty by a link, e.g.
``open_transport("rs485:/dev/ttyUSB0", baudrate=1_000_000)`` or ``"can:socketcan:can0"``.
"""

import sys
import time

from firmware_model.build import load_params
from hil.emulator import BoardThread, EmulatedBoard, PtyLink
from hil.host import Board, capture_to_trace
from hil.transport import open_transport

params = load_params(None)
board = EmulatedBoard(params)
link, path = PtyLink.open_pty()
with BoardThread(board, [link]), Board(open_transport(f"rs485:{path}")) as host:
    print(host.identify())
    spec_hash, codes = host.read_params()
    assert spec_hash == params.spec_hash32 and codes == [c.code for c in params.coefs.values()]
    rpm = lambda v: round(v / params.spec["base"]["speed_rpm"] * 2 ** params.signals["omega"].fmt.f)  # noqa: E731
    host.arm(["omega", "omega_ref", "iq_ref"], trigger="omega", level_code=rpm(50), pre_trigger=200, length=3000)
    time.sleep(0.05)
    host.start("velocity", rpm(300))
    cap = host.read_capture(host.wait_capture(5))
    host.stop()
    trace = capture_to_trace(cap, params, {"link": str(host.t)})
    print("wrote", trace.save(sys.argv[1] if len(sys.argv) > 1 else "hil_capture.npz"))
    for e in host.read_log():
        print(f"{e['t_us'] / 1e6:10.4f} s  {e['text']}")
