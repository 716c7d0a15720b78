"""XCP DAQ under the fault-injection proxy (hil/proxy.py) between pyxcp and the emulated board, on
SxI (an RS485 pty: bytes dropped, corrupted, duplicated, delayed) and on XCP on CAN (python-can
``virtual``: frames dropped, duplicated, delayed, reordered, and hit on the wire -- the bus's CRC
rejects them and the sender repeats them): every sample taken == the model's loop state of its
step (the bit-true DSP's replay of the same step), and every loss is reported exactly.  The
host's SxI reader (hil/xcp_sxi.py), the samples' assembly (hil/xcp_daq.py) and the DBC's XCP
messages by themselves."""

from __future__ import annotations

import contextlib
import random
import time
import types

import pytest

from firmware_model.build import load_params
from firmware_model.sim.firmware import EPK_SYMBOL, board_image, board_symbol_address
from hil import a2l, xcp_daq
from hil.xcp_sxi import SxiReader, frame, sum16

from .test_calibration import _velocity_target, _xcp_channel

NAMES = ["omega", "omega_ref", "iq_ref"]  # 3 int64 codes with counter and timestamp: 5 DTOs a sample


def _frames(n: int, seed: int = 1) -> list[bytes]:
    rng = random.Random(seed)
    return [frame(c, bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))) for c in range(n)]


def test_the_sxi_frame_is_the_board_s():
    """LEN, CTR, the packet, a fill byte when odd, the 16-bit sum of the words (mc_xcp_sxi_frame)."""
    f = frame(0x1234, b"\xff\x01\x02")
    assert f[:8] == bytes([3, 0, 0x34, 0x12, 0xFF, 0x01, 0x02, 0]) and len(f) == 10
    assert int.from_bytes(f[8:], "little") == (0x0003 + 0x1234 + 0x01FF + 0x0002) == sum16(f[:8])
    with pytest.raises(ValueError, match="9 bytes"):
        frame(0, bytes(9))


@pytest.mark.parametrize("fault", ["drop", "extra", "flip", "cut"])
def test_the_sxi_reader_takes_every_whole_frame_and_counts_each_lost_one(fault):
    """A stream of frames with one fault in every 7th frame (a byte lost, a byte inserted, a bit
    flipped, the frame's tail cut), fed in random pieces: every frame untouched comes out as sent,
    in order (the reader hunts for the next frame right after a bad one), no changed packet, and
    the CTR's gaps count exactly the frames not taken."""
    rng = random.Random(fault)
    fs = _frames(700)
    hit = set(range(3, 700, 7))
    stream = bytearray()
    for c, f in enumerate(fs):
        g = bytearray(f)
        if c in hit:
            k = rng.randrange(len(g))
            if fault == "drop":
                del g[k]
            elif fault == "extra":
                g.insert(k, rng.randrange(256))
            elif fault == "flip":
                g[k] ^= 1 << rng.randrange(8)
            else:
                del g[max(1, k) :]
        stream += g
    got: list[tuple[bytes, int, int]] = []
    r = SxiReader(lambda p, n, c: got.append((p, n, c)))
    i = 0
    while i < len(stream):
        n = rng.randint(1, 40)
        r.feed_bytes(bytes(stream[i : i + n]))
        i += n
    sent = {c: f for c, f in enumerate(fs)}
    assert all(sent[c][4 : 4 + n] == p for p, n, c in got)  # never a changed packet
    taken = [c for _, _, c in got]
    assert taken == sorted(taken)
    # every frame not hit is found again; a hit one only where the fault left its packet as it
    # was (a byte inserted after the checksum or equal to its neighbour: a copied byte)
    assert set(range(700)) - hit <= set(taken) and len(set(taken) & hit) < len(hit) // 4
    assert r.frames_lost == 700 - len(taken) - (0 if taken[-1] == 699 else 699 - taken[-1])
    assert r.framing_errors >= len(hit) // 2


def test_a_frame_found_inside_another_by_hunting_needs_its_ctr_in_the_window():
    """A packet that holds a whole SxI frame (valid LEN and checksum) with a CTR far off: when a
    lost byte sends the reader hunting through it, the inner frame is not taken (its CTR is not
    within CTR_WINDOW of the next expected); the frames after it are, and the loss is counted."""
    from hil.xcp_sxi import CTR_WINDOW

    inner = frame(0x4000, b"\xaa\xbb")  # 8 bytes: the whole packet of the frame that carries it
    assert (0x4000 - 2) % 0x10000 >= CTR_WINDOW
    fs = [frame(0, b"\x01"), frame(1, inner), frame(2, b"\x02\x03"), frame(3, b"\x04")]
    got: list[tuple[bytes, int]] = []
    r = SxiReader(lambda p, n, c: got.append((p, c)))
    r.feed_bytes(fs[0] + fs[1][1:] + fs[2] + fs[3])  # frame 1's first byte lost
    assert got == [(b"\x01", 0), (b"\x02\x03", 2), (b"\x04", 3)] and r.frames_lost == 1
    # the same frames on a line that was quiet before it (no frame taken yet): nothing to hold the
    # inner frame against, but it is found only by a hunt, which the first byte's loss starts
    r2 = SxiReader(lambda p, n, c: None)
    r2.feed_bytes(fs[1] + fs[2])
    assert r2.frames == 2 and r2.framing_errors == 0


def test_a_silence_ends_a_partial_frame_only_when_a_whole_frame_follows(monkeypatch):
    """The line's silence (GAP_S without bytes) marks a boundary: a frame cut short, then silence,
    then a frame -- the cut one is dropped (counted) and the next taken at once, not after it
    has filled the cut frame's length; a frame whose two halves merely came across a silence (a
    starved reader thread) is completed as it was."""
    from hil import xcp_sxi

    clock = [100.0]
    monkeypatch.setattr(xcp_sxi.time, "monotonic", lambda: clock[0])
    got: list[int] = []
    r = SxiReader(lambda p, n, c: got.append(c))
    fs = [frame(0, bytes(8)), frame(1, b"\x01\x02"), frame(2, b"\x03\x04\x05")]
    r.feed_bytes(fs[0][:5])  # LEN 8: 14 bytes to come, 5 came
    clock[0] += 2 * xcp_sxi.GAP_S
    r.feed_bytes(fs[1])  # 8 bytes: 13 held, the cut frame would need 14
    assert got == [1] and r.framing_errors == 1 and r.bytes_skipped == 5
    r.feed_bytes(fs[2][:4])
    clock[0] += 2 * xcp_sxi.GAP_S
    r.feed_bytes(fs[2][4:])
    assert got == [1, 2] and r.framing_errors == 1 and r.frames_lost == 0


def test_the_sxi_reader_passes_cobs_frames_of_a_shared_link():
    """On a link shared with the bench protocol (on_cobs given): a COBS frame at a boundary goes
    to the bench side whole (to its 0), the SxI frames around it to pyxcp's side."""
    from hil.protocol import cobs_encode

    sxi: list[int] = []
    cobs: list[bytes] = []
    r = SxiReader(lambda p, n, c: sxi.append(c), on_cobs=cobs.append)
    bench = cobs_encode(b"\x01\x05\x10\x00\x22")
    fs = _frames(4)
    r.feed_bytes(fs[0] + bench + fs[1] + fs[2] + bench + bench + fs[3])
    assert sxi == [0, 1, 2, 3] and cobs == [bench, bench, bench]


def test_xcp_on_can_frames_decode_through_the_dbc_and_back(tmp_path):
    """The DBC's XCP on CAN messages (hilkit dbc): a CTO's command, the slave's RES / ERR and DTOs
    (with the overload MSB) decode by name and re-encode to the same 8 bytes; the decoded log's
    note says what each is."""
    import cantools

    from hil import dbc, protocol

    db = cantools.database.load_file(str(dbc.write(tmp_path / "board.dbc")))
    node, x = protocol.PROTO.node_default, protocol.PROTO.xcp
    cto, slave = x["can_id_master_base"] + node, x["can_id_slave_base"] + node
    cases = [
        (cto, bytes([0xFF, 0, 0, 0, 0, 0, 0, 0]), "CONNECT", "XCP CONNECT"),
        (cto, bytes([0xF4, 7, 0, 0, 0x10, 0x20, 0, 0]), "SHORT_UPLOAD", "XCP SHORT_UPLOAD"),
        (slave, bytes([0xFF, 1, 2, 3, 4, 5, 6, 7]), "RES", "XCP RES"),
        (slave, bytes([0xFE, 0x22, 0, 0, 0, 0, 0, 0]), "ERR", "XCP ERR_OUT_OF_RANGE"),
        (slave, bytes([0x03, 9, 8, 7, 6, 5, 4, 3]), 3, "XCP DTO of ODT 3"),
        (slave, bytes([0x83, 9, 8, 7, 6, 5, 4, 3]), 0x83, "XCP DTO of ODT 3 (overload: DTOs lost before it)"),
    ]
    for fid, data, pid, note in cases:
        m = db.get_message_by_frame_id(fid)
        dec = db.decode_message(fid, data)
        assert (str(dec["pid"]) if isinstance(pid, str) else dec["pid"]) == pid
        assert db.encode_message(fid, db.decode_message(fid, data, decode_choices=False)) == data
        assert dbc._xcp_note(m.name, data) == f"  => {note}"


# --- a list's samples from a faulty DTO stream (hil.xcp_daq.assemble) ----------------------------

MODE = xcp_daq.DTO_CTR | xcp_daq.TIMESTAMP
SIZES = [(8, True), (8, True)]  # two int64 codes: ODTs of 2 + 7 + 7 bytes after PID, CTR, time
FIRST = 4


def _sample_dtos(k: int) -> list[bytes]:
    """The DTOs of period k of a list of two codes (k * 1000 + 1, -(k * 1000 + 2))."""
    data = (k * 1000 + 1).to_bytes(8, "little", signed=True) + (-(k * 1000 + 2)).to_bytes(8, "little", signed=True)
    head = bytes([FIRST, k % 256]) + (k * 100).to_bytes(4, "little") + data[:2]
    return [head, bytes([FIRST + 1]) + data[2:9], bytes([FIRST + 2]) + data[9:]]


def _assemble(dtos, **kw):
    return xcp_daq.assemble(dtos, FIRST, 3, MODE, SIZES, **kw)


def test_assemble_takes_no_sample_that_two_periods_could_have_made():
    """Periods 0..3; period 0's last ODT and period 1's first two lost: period 0's first two
    ODTs and period 1's last have a sample's PIDs in order, but no counter says whose the last
    is -- not taken, counted unconfirmed, on CAN (the next first ODT's counter is 2, not 1) and
    on SxI (the frames' CTRs have a gap); a copy is dropped; each sample taken is its period's."""
    per = [_sample_dtos(k) for k in range(4)]
    dtos = per[0][:2] + per[1][2:] + per[2] + [per[2][2]] + per[3]
    ctrs = [0, 1, 5, 6, 7, 8, 8, 9, 10, 11]  # SxI's frame counters: 2, 3, 4 lost; the copy's
    a = _assemble(dtos)
    assert [s.t_us for s in a.samples] == [200] and a.samples[0].codes == [2001, -2002]
    assert (a.copies, a.unconfirmed, a.dropped) == (1, 2, 0)  # period 3 too: nothing after it tells
    a = _assemble(dtos, ctrs=ctrs)  # SxI: period 3's CTRs are consecutive, the mixed ones not
    assert [s.t_us for s in a.samples] == [200, 300] and a.samples[1].codes == [3001, -3002]
    assert (a.copies, a.unconfirmed, a.dropped) == (1, 1, 0)
    # with the slave's count of DTOs sent equal to those received (none lost), period 3 is taken;
    # on SxI consecutive CTRs prove it by themselves
    whole = per[2] + per[3]
    assert [s.t_us for s in _assemble(whole, sent=6).samples] == [200, 300]
    assert [s.t_us for s in _assemble(whole, ctrs=list(range(6))).samples] == [200, 300]
    assert [s.t_us for s in _assemble(whole).samples] == [200]  # period 3 unconfirmed
    # prescaler 2: the next first ODT's counter is 2 on
    a = _assemble(per[0] + per[2], prescaler=2)
    assert [s.t_us for s in a.samples] == [0] and a.unconfirmed == 1
    # a DTO out of order breaks its sample: none taken from it, its DTOs counted
    a = _assemble(per[0] + [per[1][0], per[1][2], per[1][1]] + per[2] + per[3], sent=12)
    assert [s.t_us for s in a.samples] == [0, 200, 300] and a.dropped == 3


# --- the board through the proxy ---------------------------------------------------------------


@contextlib.contextmanager
def _board_behind(tmp_path, transport: str, plan):
    """The emulated board (time standing still: the test steps it) at the A2L's addresses, the
    fault proxy between it and the XCP master on ``transport`` (on CAN the bench protocol's host
    behind it too, beside pyxcp; with SxI on a clean CAN channel): yields (params, A2L text, board, the XCP link, proxy, host)."""
    from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink
    from hil.host import Board
    from hil.proxy import CanProxy, Rs485Proxy
    from hil.transport import open_transport

    params = load_params(None)
    elf = board_image(params)
    a2l.write(params, tmp_path / "board.a2l", elf)
    text = (tmp_path / "board.a2l").read_text()
    board = EmulatedBoard(params, xcp_base=board_symbol_address(elf), xcp_epk=board_symbol_address(elf, EPK_SYMBOL))
    chan = _xcp_channel(tmp_path)
    if transport == "sxi":
        pty, board_path = PtyLink.open_pty()
        links: list = [CanLink("virtual", chan), pty]
        proxy: Rs485Proxy | CanProxy = Rs485Proxy(board_path, plan=plan)
        link = f"rs485:{proxy.host_path}"
    else:  # the bench host behind the proxy too: it sends nothing while the faults are on
        links = [CanLink("virtual", chan + "_board")]
        proxy = CanProxy(("virtual", chan), ("virtual", chan + "_board"), plan=plan)
        link = f"can:virtual:{chan}"
    with BoardThread(board, links, speed=0.0), proxy:
        proxy.quiet()
        with Board(open_transport(f"can:virtual:{chan}"), timeout=0.2, retries=3) as host:
            yield params, text, board, link, proxy, host


def _settled(count, quiet_s: float = 0.04, timeout_s: float = 5.0) -> None:
    """Until ``count()`` has not changed for ``quiet_s`` (what was sent has arrived or is lost)."""
    t0, last, since = time.monotonic(), -1, time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        n = count()
        if n != last:
            last, since = n, time.monotonic()
        elif time.monotonic() - since > quiet_s:
            return
        time.sleep(0.002)


def _record_through_faults(tmp_path, transport: str, plan, periods: int):
    """A DaqRecording of :data:`NAMES` during a velocity step, the proxy's faults on while the
    DTOs stream (off for the commands, whose faults the read and calibration tests cover): (the
    recording, its losses, {board time in us: the model's loop state of that step}, the proxy's
    counts, the SxI reader's counts or None).  The model's replay: the bit-true DSP (Python) on
    the emulated board's own ideal plant from rest, the same step (hil.bench's model of a run),
    its state after step j that of the board's j-th period since the motion started."""
    from hil.bench import _ideal_plant_states
    from hil.xcp_host import DaqRecording, XcpBoard

    with _board_behind(tmp_path, transport, plan) as (params, text, board, link, proxy, host):
        target = _velocity_target(params)
        run = types.SimpleNamespace(params=params, mode="velocity", controller="rcsmc")
        model = _ideal_plant_states(run, target, periods)  # type: ignore[arg-type]
        with XcpBoard(link, text, timeout=0.5) as xb:
            rec = DaqRecording(xb, NAMES)
            rec.start()
            host.start("velocity", target, "rcsmc")
            k0 = board.k
            state_at = {(k0 + j) * 100: [int(m[n][0]) for n in NAMES] for j, m in enumerate(model)}
            proxy.noisy()
            for _ in range(periods // 25):
                board.run(25)
                _settled(lambda: len(xb.recorder.dtos))
            proxy.quiet()
            _settled(lambda: len(xb.recorder.dtos))
            rec.stop()
            host.stop()
            losses = rec.losses()
            got = rec.assembly()
            sxi = dict(xb.sxi.stats()) if xb.sxi is not None else None
        stats = dict(proxy.stats)
    return rec, got, losses, state_at, stats, sxi


def _check_samples(got, losses, state_at, n_odts: int) -> None:
    """Every sample taken == the model's loop state of its step (its timestamp names the step), in order,
    its DTO CTR the step's; the samples missed by the counter's steps are exactly the steps
    between the first and the last sample taken that were not taken."""
    ts = [s.t_us for s in got.samples]
    assert ts == sorted(set(ts)), "samples out of order or twice"
    for s in got.samples:
        assert s.codes == state_at[s.t_us], s.t_us
        assert not s.overload
    k0 = ts[0] // 100
    assert all((s.ctr - got.samples[0].ctr) % 256 == (s.t_us // 100 - k0) % 256 for s in got.samples)
    span = (ts[-1] - ts[0]) // 100 + 1
    assert losses["samples"] == len(ts) and losses["samples"] + losses["samples_missed"] == span
    assert len({v[0] for v in state_at.values()}) > 50  # a motion: the codes change


@pytest.mark.gcc
def test_xcp_daq_on_sxi_through_the_fault_proxy_takes_no_wrong_sample_and_counts_every_loss(tmp_path):
    """pyxcp over SxI through hil.proxy's RS485 proxy (bytes to the host dropped, corrupted,
    duplicated and delayed 10 ms, 4e-4 each, seed 3): over 1000 periods every sample taken ==
    its step's state in the model's replay -- a corrupted or a cut frame fails its checksum, a
    frame found again after a lost or an extra byte carries its CTR -- and the losses are
    exact: the DTOs the slave sent
    less those received == the frames the SxI reader's CTR shows lost, the samples missed by the
    DTO CTR == the steps not taken."""
    from hil.proxy import FaultPlan

    plan = FaultPlan(drop=4e-4, corrupt=4e-4, duplicate=4e-4, delay=4e-4, delay_s=0.01, seed=3, directions=("to_host",))
    rec, got, losses, state_at, stats, sxi = _record_through_faults(tmp_path, "sxi", plan, 1000)
    print(f"[xcp daq sxi faults] {losses}; reader {sxi}; proxy {stats}")
    for kind in ("dropped", "corrupted", "duplicated", "delayed"):
        assert stats[f"to_host.{kind}"] >= 5, (kind, stats)
    _check_samples(got, losses, state_at, len(rec.odts))
    assert losses["dtos_lost"] == sxi["sxi_frames_lost"] > 0
    assert losses["dtos_sent"] == 1000 * len(rec.odts)
    # every DTO received is in a sample taken, or counted as dropped or unconfirmed
    received = losses["dtos_sent"] - losses["dtos_lost"]
    n = len(rec.odts)
    assert losses["samples"] * n + losses["dtos_dropped"] + losses["samples_unconfirmed"] * n == received
    assert losses["samples"] > 800 and losses["samples_missed"] > 20


@pytest.mark.gcc
def test_xcp_daq_on_can_through_the_fault_proxy_takes_no_wrong_sample_and_counts_every_loss(tmp_path):
    """pyxcp over XCP on CAN through hil.proxy's CAN proxy (frames to the host dropped,
    duplicated, delayed 5 ms, reordered, 2 % each, and 2 % hit on the wire -- ``can_corrupt="crc"``:
    the bus's CRC rejects a frame and its sender repeats it, so it arrives once, late, unchanged:
    XCP on CAN has no checksum of its own and needs none; seed 11): over 1000 periods every sample
    taken == its step's state in the model's replay, and the losses are exact: DTOs lost == the
    frames the proxy dropped, copies dropped == the frames it duplicated, the samples missed by the DTO CTR == the
    steps not taken; a sample with a DTO out of order is not taken (counted)."""
    from hil.proxy import FaultPlan

    plan = FaultPlan(
        drop=0.02,
        duplicate=0.02,
        delay=0.02,
        delay_s=0.005,
        reorder=0.02,
        corrupt=0.02,
        can_corrupt="crc",
        seed=11,
        directions=("to_host",),
    )
    rec, got, losses, state_at, stats, _ = _record_through_faults(tmp_path, "can", plan, 1000)
    print(f"[xcp daq can faults] {losses}; proxy {stats}")
    for kind in ("dropped", "corrupted", "duplicated", "delayed", "reordered"):
        assert stats[f"to_host.{kind}"] >= 10, (kind, stats)
    _check_samples(got, losses, state_at, len(rec.odts))
    assert losses["dtos_sent"] == 1000 * len(rec.odts)
    assert losses["dtos_lost"] == stats["to_host.dropped"]
    assert losses["dtos_copied"] == stats["to_host.duplicated"]
    n = len(rec.odts)
    received = losses["dtos_sent"] - losses["dtos_lost"]
    assert losses["samples"] * n + losses["dtos_dropped"] + losses["samples_unconfirmed"] * n == received
    assert losses["samples"] > 700 and losses["samples_missed"] > 50
