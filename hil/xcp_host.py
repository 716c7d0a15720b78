"""The host's XCP master: pyxcp, unmodified, on the board's slave (``dsp_c/src/mc_xcp.c``), with
every name resolved through the board's A2L (:mod:`hil.a2l`).

The link picks pyxcp's transport: ``rs485:PORT`` XCP on SxI (the A2L's XCP_ON_SxI frame,
:func:`hil.xcp_daq.pyxcp_sxi_config`), ``can:INTERFACE:CHANNEL`` XCP on CAN (the A2L's ids for the
node).  A session connects, reads the board's EPK at the A2L's ADDR_EPK and refuses an A2L whose
EPK differs (:class:`EpkMismatch`: the A2L of another build) before anything is written.

What XCP covers here: reading and calibrating the parameter table (SHORT_UPLOAD, SET_MTA +
DOWNLOAD: the slave stages a code's bytes and applies whole codes through the bench write's
check; in master block mode when the slave states it, as this board's does) and measurement
(DAQ, :mod:`hil.xcp_daq`), and flashing by PGM (:mod:`hil.xcp_flash`).  What it does not --
motion commands, the keyed reset, capture into the board's ring, the event log -- stays the bench
protocol's (:mod:`hil.host`), on the same links.

pyxcp's error handler (which repeats a command after a timeout) is off for a session: it repeats
a DOWNLOAD after SET_MTA to the start of the whole write, not to the lost DOWNLOAD's address
(mc_xcp.h).  A code goes as one block (DOWNLOAD of 8 + DOWNLOAD_NEXT of the rest): a lost or
copied packet is the slave's ERR_SEQUENCE, nothing applied, and only the last packet acts.
Answers no request took (a late one after a timeout, a copy from the link, the slave's answers
to the packets sent after a refused block start) are dropped before each command, so none is
read as the next command's; after a timeout the next command is preceded by SYNCH and every
answer before the slave's ERR_CMD_SYNCH is dropped: the slave answers in order, so a late answer
of the command that timed out comes before it however late it is (a stray ERR_CMD_SYNCH taken
as a command's answer -- a SYNCH of its own that timed out -- is an answer out of step, a timeout).  A negative answer raises
:class:`XcpRefused` with the slave's code; a timeout :class:`XcpTimeout`; :attr:`XcpBoard.outcome`
counts calibrations answered and those whose last DOWNLOAD (the one that applies the code) went
without an answer (``hilkit board``'s "may have acted" line).
"""

from __future__ import annotations

import logging
from contextlib import ExitStack
from typing import Any

from . import a2l, xcp_daq
from .transport import TransportError
from .xcp_sxi import SharedLink, SxiReader

#: the negative answers' names (XCP part 2) the slave gives
ERRORS = {
    0x00: "ERR_CMD_SYNCH",
    0x11: "ERR_DAQ_ACTIVE",
    0x20: "ERR_CMD_UNKNOWN",
    0x21: "ERR_CMD_SYNTAX",
    0x22: "ERR_OUT_OF_RANGE",
    0x23: "ERR_WRITE_PROTECTED",
    0x24: "ERR_ACCESS_DENIED",
    0x29: "ERR_SEQUENCE",
    0x2A: "ERR_DAQ_CONFIG",
    0x30: "ERR_MEMORY_OVERFLOW",
    0x31: "ERR_GENERIC",
    0x32: "ERR_VERIFY",
    0x33: "ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE",
}
#: bytes of one code, of a SHORT_UPLOAD and of a DOWNLOAD in the slave's 8-byte CTOs
CODE_BYTES, UPLOAD_MAX, DOWNLOAD_MAX = 8, 7, 6


class XcpRefused(RuntimeError):
    """The slave answered a command negatively (``code``: its XCP error code)."""

    def __init__(self, what: str, code: int):
        self.code, self.name = code, ERRORS.get(code, f"error 0x{code:02X}")
        super().__init__(f"the board refused {what}: {self.name} (XCP 0x{code:02X})")


class XcpTimeout(TimeoutError):
    pass


class EpkMismatch(ValueError):
    """The board's EPK is not the A2L's: the A2L describes another build."""


def pyxcp_config(link: str, node: int | None = None) -> tuple[str, dict]:
    """(pyxcp transport name, configuration) reaching the board over ``link``."""
    kind, _, chan = link.partition(":")
    if kind == "rs485":
        return "sxi", xcp_daq.pyxcp_sxi_config(chan)
    if kind == "can":
        iface, _, channel = chan.partition(":")
        return "can", xcp_daq.pyxcp_can_config(iface, channel, node)
    raise ValueError(f"link {link!r}: XCP runs on rs485:PORT (SxI) or can:INTERFACE:CHANNEL")


class XcpBoard:
    """A pyxcp session with the board, its names from an A2L's text (see the module doc)."""

    def __init__(
        self, link: str, a2l_text: str, node: int | None = None, timeout: float | None = None, shared: Any = None
    ):
        """``shared``: the bench protocol's open transport on the same link (a bench run measuring
        over DAQ): on RS485 the two share its port (:class:`hil.xcp_sxi.SharedLink`); on a logged
        CAN link pyxcp's frames go to its log too (``tap_bus``)."""
        self.link = link
        self.shared = shared
        self.cal = a2l.calibrations(a2l_text)
        self.meas = a2l.measured(a2l_text)
        self.epk, self.addr_epk = a2l.mod_par_epk(a2l_text)
        self.transport, self.config = pyxcp_config(link, node)
        # pyxcp's Master sets its error handling from this when it starts (see the module doc)
        self.config["General"] = {"disable_error_handling": True}
        self.timeout = timeout
        self.outcome: dict[str, list[int]] = {}
        self.block = False  # the slave takes master block mode (GET_COMM_MODE_INFO)
        self._out_of_step = False  # a command went without its answer: SYNCH before the next
        self.gone = False  # the board restarted (PROGRAM_RESET): no DISCONNECT to send
        self._stack = ExitStack()
        self.xm: Any = None  # pyxcp's Master once entered
        self.sxi: SxiReader | None = None  # the SxI link's reader (pyxcp's transport's receiver)

    def __enter__(self) -> XcpBoard:
        from pyxcp.config import create_application_from_config
        from pyxcp.master import Master
        from pyxcp.master.errorhandler import disable_error_handling

        try:
            app = create_application_from_config(self.config, log_level=logging.ERROR)
            if self.timeout is not None:  # a Transport-level key: create_application_from_config sets only the layers'
                app.transport.timeout = self.timeout
            self._stack.callback(disable_error_handling, False)  # pyxcp's default for who comes next
            self.recorder = _dto_recorder()
            port = None
            if self.shared is not None and self.transport == "sxi":
                shared = SharedLink(self.shared)
                self._stack.callback(shared.close)  # after pyxcp's Master has left
                port = shared.sxi
            elif self.shared is not None and hasattr(self.shared, "tap_bus"):  # a logged CAN link
                port = self.shared.tap_bus()
                self._stack.callback(port.shutdown)
            try:
                master = Master(self.transport, config=app, policy=self.recorder, transport_layer_interface=port)
                self.xm = self._stack.enter_context(master)
            except Exception as e:  # serial.SerialException, can.CanError, OSError: pyxcp's opening
                raise TransportError(f"cannot open {self.link} for XCP: {e}") from e
            self.sxi = None
            if self.transport == "sxi":  # pyxcp's receiver never resynchronises: hil.xcp_sxi's
                self.sxi = self.xm.transport.receiver = SxiReader(self.xm.transport.frame_dispatcher)
            res = self._call("CONNECT", self.xm.connect)
            self._stack.callback(self._disconnect)
            if res.commModeBasic.optional:
                info = self._call("GET_COMM_MODE_INFO", self.xm.getCommModeInfo)
                self.block = bool(info.commModeOptional.masterBlockMode) and info.maxBs >= 2
            try:
                got = self.upload(self.addr_epk, len(self.epk.encode()))
            except XcpRefused as e:  # nothing readable there: not the image the A2L was made from
                raise EpkMismatch(
                    f"the board on {self.link} has no EPK at the A2L's ADDR_EPK 0x{self.addr_epk:X} ({e.name}): "
                    "an A2L of another build (generate it from the board's image: hilkit a2l)"
                ) from None
            if got != self.epk.encode():
                raise EpkMismatch(
                    f"the board on {self.link} is build {got.decode(errors='replace')!r}, the A2L's EPK "
                    f"{self.epk!r}: an A2L of another build (generate it from the board's image: hilkit a2l)"
                )
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self._stack.close()

    def _disconnect(self) -> None:
        if self.gone:  # a restarted slave is disconnected and silent
            return
        try:
            self.xm.disconnect()
        except Exception:  # noqa: BLE001 -- leaving must not hide what went wrong before
            pass

    def _call(self, what: str, fn, *args, inside_block: bool = False):
        from pyxcp.types import XcpResponseError, XcpTimeoutError

        if not inside_block:  # inside a block the answer held may be its start's refusal
            if self._out_of_step:
                self._synch()
            self._drop_stale()
        try:
            return fn(*args)
        except XcpResponseError as e:
            if int(e.get_error_code()) == 0x00:  # ERR_CMD_SYNCH: the answer to a SYNCH, not to this
                self._lost_step()
                raise XcpTimeout(f"an answer out of step for {what} on {self.link} (ERR_CMD_SYNCH)") from None
            raise XcpRefused(what, int(e.get_error_code())) from None
        except XcpTimeoutError as e:
            self._lost_step()
            raise XcpTimeout(f"no answer to {what} from the board on {self.link}: {str(e).splitlines()[0]}") from None

    def _lost_step(self) -> None:
        """A command went without its answer: the link is resynchronised before the next one."""
        self._resync()
        self._out_of_step = True

    def _synch(self) -> None:
        """SYNCH, and the answers before the slave's ERR_CMD_SYNCH dropped (see the module doc)."""
        from pyxcp.transport.base import EmptyFrameError
        from pyxcp.types import Command

        t = self.xm.transport
        self._drop_stale()
        t.block_request(Command.SYNCH)  # sent without taking an answer: they are read here
        while True:
            try:
                pdu = t.get()
            except EmptyFrameError:
                self._resync()
                raise XcpTimeout(f"no answer to SYNCH from the board on {self.link}") from None
            if len(pdu) >= 2 and pdu[0] == 0xFE and pdu[1] == 0x00:
                break
        self._out_of_step = False

    def _drop_stale(self) -> None:
        """Drop the answers pyxcp holds that no request took (see the module doc)."""
        t = self.xm.transport
        with t.resQueue_condition:
            t.resQueue.clear()

    def _resync(self) -> None:
        """After a timeout on SxI: the line is quiet, so the next byte begins a frame (the board
        drops its partial frame after the same silence; :class:`hil.xcp_sxi.SxiReader` also
        hunts for the next frame by itself)."""
        if self.sxi is not None:
            self.sxi.reset()

    def upload(self, address: int, n: int) -> bytes:
        """``n`` bytes at XCP address ``address`` (SHORT_UPLOADs of at most 7)."""
        from pyxcp.types import Command

        out = b""
        while len(out) < n:
            k = min(UPLOAD_MAX, n - len(out))
            # the answer whole (pyxcp's shortUpload cuts it to the length asked): one of another
            # length is another command's (a copy arriving late), never data.  Reads of 7 and 1
            # alternate, so such an answer is met by a request of another length
            a = (address + len(out)).to_bytes(4, "little")
            got = bytes(self._call("SHORT_UPLOAD", self.xm.transport.request, Command.SHORT_UPLOAD, k, 0, 0, *a))
            if len(got) != k:
                self._lost_step()
                raise XcpTimeout(f"an answer out of step for SHORT_UPLOAD on {self.link} ({len(got)} bytes for {k})")
            out += got
        return out

    def calibration(self, name: str) -> a2l.Quantity:
        try:
            return self.cal[name]
        except KeyError:
            raise KeyError(f"{name!r}: no CHARACTERISTIC of that name in the A2L") from None

    def measurement(self, name: str) -> a2l.Quantity:
        try:
            return self.meas[name]
        except KeyError:
            raise KeyError(f"{name!r}: no MEASUREMENT of that name in the A2L") from None

    def read(self, name: str) -> int:
        """The code of CHARACTERISTIC ``name`` (int64, little-endian)."""
        return int.from_bytes(self.upload(self.calibration(name).address, CODE_BYTES), "little", signed=True)

    def write(self, name: str, code: int) -> None:
        """Calibrate CHARACTERISTIC ``name`` to ``code``: SET_MTA + its 8 bytes as one block
        (DOWNLOAD 8 with 6, DOWNLOAD_NEXT 2), or standard DOWNLOADs of 6 + 2 where the slave has no
        block mode; applied by the board once whole.  A READ_ONLY object or a code outside the
        A2L's limits is refused here (ValueError), before anything is sent; the board's own
        refusal raises :class:`XcpRefused` with nothing applied."""
        c = self.calibration(name)
        lo, hi = c.code_range()
        if c.read_only:
            raise ValueError(f"{name} is READ_ONLY in the A2L (fixed by the build)")
        if not lo <= code <= hi:
            raise ValueError(f"{name}: code {code} outside the A2L's limits {lo} .. {hi}")
        data = code.to_bytes(CODE_BYTES, "little", signed=True)
        self._call("SET_MTA", self.xm.setMta, c.address)
        chunks = [data[k : k + DOWNLOAD_MAX] for k in range(0, CODE_BYTES, DOWNLOAD_MAX)]
        for chunk in chunks[:-1]:  # staged only: nothing acts before the last
            # in a block not answered: a refusal of it is the answer to the last packet
            self._call(f"DOWNLOAD of {name}", self.xm.download, chunk, CODE_BYTES if self.block else None)
        counts = self.outcome.setdefault("xcp calibration", [0, 0])
        last: tuple[Any, ...] = (self.xm.download, chunks[-1])
        if self.block:
            last = (self.xm.downloadNext, chunks[-1], len(chunks[-1]), True)
        try:
            self._call(f"DOWNLOAD of {name}", *last, inside_block=self.block)
        except XcpTimeout:
            counts[1] += 1
            raise
        counts[0] += 1


def channel_measurement(meas: dict, channel: str) -> str | None:
    """The A2L MEASUREMENT of capture channel ``channel`` (``eso_z1``: ``eso.z1``), None when the
    A2L has none."""
    for name in (channel, channel.replace("_", ".", 1)):
        if name in meas:
            return name
    return None


def _dto_recorder():
    """A pyxcp frame policy keeping every DTO (PID first) as it arrives, in order, with its
    transport counter."""
    from pyxcp.transport.transport_ext import FrameAcquisitionPolicy, FrameCategory

    class DtoRecorder(FrameAcquisitionPolicy):
        def __init__(self):
            super().__init__(None)
            self.dtos: list[bytes] = []
            self.ctrs: list[int] = []  # each DTO's transport counter (SxI: the frame's CTR)

        def feed(self, category, counter, timestamp, payload):
            if category == FrameCategory.DAQ:
                self.ctrs.append(int(counter))
                self.dtos.append(bytes(payload))

        def finalize(self):
            pass

    return DtoRecorder()


class DaqRecording:
    """One DAQ list of A2L MEASUREMENTs on the velocity-loop event (event 0), each sample with the
    DTO CTR and the slave's 1 us timestamp, configured by pyxcp's commands (:func:`hil.xcp_daq.configure`),
    read from the DTOs pyxcp received.  :meth:`trace` is the recording as a Trace (units and
    conversions the A2L's): ``Trace.save("x.mf4")`` writes it as MF4."""

    MODE = xcp_daq.DTO_CTR | xcp_daq.TIMESTAMP

    def __init__(self, xb: XcpBoard, names: list[str], prescaler: int = 1):
        self.xb, self.names, self.prescaler = xb, list(names), prescaler
        self.q = [xb.measurement(n) for n in self.names]
        self.odts = xcp_daq.odt_entries([q.address for q in self.q], self.MODE, [q.size for q in self.q])
        self.first = 0
        self.sent0: int | None = None  # the slave's DTO count at the start
        self.sent: int | None = None  # DTOs it sent from start to stop

    #: the slave's count of DTOs queued (an A2L MEASUREMENT): read before and after, it tells the
    #: DTOs the link lost
    SENT = "xcp_daq_dtos"

    def _sent(self) -> int | None:
        q = self.xb.meas.get(self.SENT)
        if q is None:
            return None
        return int.from_bytes(self.xb.upload(q.address, q.size), "little")

    def start(self) -> None:
        xm = self.xb.xm
        self.first = self.xb._call("the DAQ list", xcp_daq.configure, xm, self.odts, self.MODE, 0, self.prescaler)
        self.sent0, self.sent = self._sent(), None
        self.xb.recorder.dtos.clear()
        self.xb.recorder.ctrs.clear()
        self.xb._call("START_STOP_SYNCH", xm.startStopSynch, 0x01)

    def stop(self) -> None:
        """Stop the list; the slave's DTO count then tells how many it sent (its answer comes after
        the last DTO)."""
        self.xb._call("START_STOP_SYNCH", self.xb.xm.startStopSynch, 0x00)
        now = self._sent()
        if now is not None and self.sent0 is not None:
            self.sent = (now - self.sent0) % 2**32

    def assembly(self) -> xcp_daq.Assembly:
        """The samples received (:func:`hil.xcp_daq.assemble`: copies dropped, a sample taken only
        when its DTOs are surely its own)."""
        rec = self.xb.recorder
        got = [(d, c) for d, c in zip(list(rec.dtos), list(rec.ctrs)) if d]
        dtos = [d for d, _ in got]
        ctrs = [c for _, c in got] if self.xb.sxi is not None else None
        sizes = [(q.size, q.signed) for q in self.q]
        return xcp_daq.assemble(dtos, self.first, len(self.odts), self.MODE, sizes, self.prescaler, ctrs, self.sent)

    def samples(self) -> tuple[list[xcp_daq.Sample], int]:
        """(the whole samples taken, DTOs not in one: parts of an incomplete or unconfirmed sample)."""
        a = self.assembly()
        return a.samples, a.dropped + a.unconfirmed * len(self.odts)

    def losses(self, a: xcp_daq.Assembly | None = None) -> dict[str, int | None]:
        """What the recording lost, as a master reports it: samples missed by the DTO CTR's steps
        (periods between samples taken, by the prescaler; a run of 256 or more missed counts mod
        256), DTOs lost on the link (the slave's count of DTOs sent less the DTOs received once;
        None where the A2L has no count), copies dropped, DTOs of no whole sample, whole samples
        not taken (unconfirmed), and the slave's overload flags."""
        a = a or self.assembly()
        ctr = [g.ctr or 0 for g in a.samples]  # the list's mode has DTO_CTR: never None
        p = self.prescaler
        missed = sum(((b - c) % 256) // p - 1 for c, b in zip(ctr, ctr[1:]) if (b - c) % 256 != p % 256)
        received = len([d for d in self.xb.recorder.dtos if d]) - a.copies
        return {
            "samples": len(a.samples),
            "samples_missed": missed,
            "counter_gaps": sum(1 for c, b in zip(ctr, ctr[1:]) if (b - c) % 256 != p % 256),
            "dtos_sent": self.sent,
            "dtos_lost": None if self.sent is None else self.sent - received,
            "dtos_copied": a.copies,
            "dtos_dropped": a.dropped,
            "samples_unconfirmed": a.unconfirmed,
            "overloads": sum(g.overload for g in a.samples),
        }

    def trace(self):
        """The recording: per MEASUREMENT ``NAME`` (physical, the A2L's conversion and unit) and
        ``NAME_code`` (the code, unit ``code (S,I,F)`` of the conversion's format: MF4 keeps the
        conversion), ``daq_ctr`` (the DTO CTR); t from the timestamps (0 at the first sample)."""
        import numpy as np

        from firmware_model.sim.trace import Trace

        a = self.assembly()
        got, lost = a.samples, self.losses(a)
        ts = np.array([g.t_us for g in got], dtype=np.int64)
        t_us = np.concatenate([[0], np.cumsum(np.diff(ts) % 2**32)]) if len(ts) else ts  # the 32-bit wrap unfolded
        sig, units = {}, {}
        for i, (name, q) in enumerate(zip(self.names, self.q)):
            code = np.array([g.codes[i] for g in got], dtype=np.int64)
            if q.fmt and q.factor != 2.0 ** -int(q.fmt.strip("()").split(",")[2]):
                raise ValueError(f"MEASUREMENT {name}: factor {q.factor} is not 2**-F of {q.fmt}")
            sig[name], units[name] = q.physical(code.astype(np.float64)), q.unit
            sig[f"{name}_code"], units[f"{name}_code"] = code, f"code {q.fmt}" if q.fmt else "code"
        sig["daq_ctr"], units["daq_ctr"] = np.array([g.ctr for g in got], dtype=np.int64), ""
        meta = {
            "source": "xcp daq",
            "link": self.xb.link,
            "epk": self.xb.epk,
            "event": a2l.event_names()[0],  # the velocity-loop event (MC_XCP_EVENT_VELOCITY_LOOP)
            "prescaler": self.prescaler,
            "t0_us": int(ts[0]) if len(ts) else 0,
            **{k: -1 if v is None else v for k, v in lost.items()},
        }
        return Trace(t_us * 1e-6, sig, units, meta)
