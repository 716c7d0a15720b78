"""The host side of the bench protocol: :class:`Board`, a client over any :class:`Transport`.

Every request is answered or fails with an exception that says what and where:
:class:`BoardTimeout` (no valid answer within ``timeout`` s, after ``retries`` repeats of
the same seq -- bounded: at most ``(retries + 1) * timeout`` s), :class:`BoardError` (the
board answered with an error code), :class:`HashMismatch` (the host refuses to send a
parameter set made for another build: its build hash, over formats, tables, rates, sizes and
FPGA codes, is not the board's; runtime DSP gains may differ).  Corrupted answers (CRC, framing) are counted in
``stats`` and retried; the board answers a repeated seq from its reply cache, so a retry
never executes a command twice.

Two things outlast one request:

* **Outcome** (:meth:`Board.may_have_acted`): every state-changing request (:data:`ACTING`) is
  recorded as answered ok or as sent without an answer, so a caller that fails half-way can
  say whether the board may have acted.  A refusal (an error code) did not act: the firmware
  checks every field before it applies any.
* **Link loss** (``link_loss_s``, default :data:`LINK_LOSS_S`): the capture read-out
  (:meth:`Board.read_capture`) and :func:`hil.flash.flash_with_resume` ride out a link that
  stays silent or down for up to that long -- they reopen the transport and resume where
  the last good answer left off -- and only then give up.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_model.build import build_hash32

from . import protocol
from .transport import Transport, TransportError

#: seconds a link may stay silent or down before a capture read-out or a flash gives up: a
#: replugged adapter or a bench cable moved by hand comes back within a few seconds
LINK_LOSS_S = 10.0
#: the requests that change the board's state (a refusal changes nothing)
ACTING = (
    "param_write",
    "motion_start",
    "motion_stop",
    "motion_set",
    "motion_set_axes",
    "motion_start_axes",
    "capture_arm",
    "reset",
    "flash_begin",
    "flash_write",
    "flash_verify",
    "flash_commit",
)
#: the smallest capture block the read-out shrinks to (bytes, a multiple of 4)
MIN_BLOCK = 32
#: read-outs again from the start after a whole capture fails its CRC-32.  A CRC-16 passes a
#: broken packet with probability 2**-16; at 1e-3 faults per byte a 12 kB read-out receives
#: ~80 broken ones, so about one read-out in 800 holds a wrong block (seen in the fault tests)
CAPTURE_REREADS = 2


class BoardTimeout(TimeoutError):
    pass


class CaptureIncomplete(BoardTimeout):
    """The capture read-out got no good block for longer than its link-loss bound: where it
    stopped (``offset`` of ``total``), the bytes read before it (``partial``, resumed by
    ``read_capture(partial=...)``), and how long the link was silent (``silent_s``)."""

    def __init__(
        self, offset: int, total: int, partial: bytes, cause: BaseException, silent_s: float = 0.0, bound_s: float = 0.0
    ):
        self.offset, self.total, self.partial = offset, total, partial
        self.silent_s, self.bound_s, self.cause = silent_s, bound_s, cause
        super().__init__(
            f"capture_read: no good block for {silent_s:.1f} s (link-loss bound {bound_s:g} s) "
            f"at offset {offset} of {total} bytes ({cause}); the {len(partial)} bytes read before it "
            f"are kept (read_capture(partial=...) resumes there) and the board keeps the whole capture "
            f"until it is re-armed or reset"
        )


def describe_outcome(outcome: dict[str, list[int]]) -> list[str]:
    """``{cmd: [answered, unanswered]}`` as ``"cmd answered"``, ``"cmd sent without an answer
    (x3)"``, ... in the order the commands were first sent."""
    out = []
    for cmd, counts in outcome.items():
        for n, what in zip(counts, ("answered", "sent without an answer")):
            if n:
                out.append(f"{cmd} {what}" + (f" (x{n})" if n > 1 else ""))
    return out


class BoardError(RuntimeError):
    def __init__(self, cmd: str, code: int):
        self.cmd, self.code, self.name = cmd, code, protocol.PROTO.error_name(code)
        super().__init__(f"board refused {cmd}: {self.name} (error {code})")


class HashMismatch(ValueError):
    pass


class VersionMismatch(BoardError):
    """The board speaks another protocol version than this host (hil/protocol.toml)."""

    def __init__(self, version: int):
        self.cmd, self.code, self.name = "identify", -1, "version"
        self.version = version
        RuntimeError.__init__(
            self,
            f"the board speaks protocol {version}, this host {protocol.PROTO.version} (hil/protocol.toml): "
            f"flash a firmware of this protocol or use the host of the board's",
        )


MOTION_MODES = {"position": 0, "velocity": 1}
CONTROLLERS = {"rcsmc": 0, "csmc": 1, "pi": 2}
EDGES = {"rising": 0, "falling": 1, "either": 2, "immediate": 3}
CAPTURE_STATES = {0: "idle", 1: "armed", 2: "triggered", 3: "done"}


@dataclass
class Capture:
    """A capture as read out: raw i32 words (samples x channels) and its settings."""

    channels: list[str]
    words: np.ndarray  # (length, n_channels) int32
    pre_trigger: int
    decimation: int
    sample_hz: int
    trigger_t_us: int
    crc32: int


class Board:
    """Client of one board (``node``) on ``transport``."""

    def __init__(
        self,
        transport: Transport,
        node: int | None = None,
        timeout: float | None = None,
        retries: int | None = None,
        link_loss_s: float | None = None,
    ):
        self.t = transport
        self.node = protocol.PROTO.node_default if node is None else node
        self.timeout = protocol.PROTO.timeout_s if timeout is None else timeout
        self.retries = protocol.PROTO.retries if retries is None else retries
        self.link_loss_s = LINK_LOSS_S if link_loss_s is None else link_loss_s
        # a random start: a new host process does not repeat the last one's (seq, packet),
        # which the board would answer from its reply cache
        self.seq = int.from_bytes(os.urandom(1), "little")
        self.stats = {"requests": 0, "retries": 0, "bad_packets": 0, "stale": 0, "reconnects": 0, "capture_rereads": 0}
        self.last_rtt_s = 0.0
        self.last_answer_t = -float("inf")  # monotonic time of the last valid answer
        #: per state-changing command: [answered ok, sent without an answer]
        self.outcome: dict[str, list[int]] = {}
        self.capture_block = 0  # the block size the next capture read-out starts with (0: the largest)

    def close(self):
        self.t.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- the request/response engine ---------------------------------------------------
    def request(self, cmd: str, **fields) -> dict:
        return self._request(cmd, fields, self.retries)

    def _request(self, cmd: str, fields: dict, retries: int, early_s: float | None = None) -> dict:
        """One request, repeated (same seq) ``retries`` times after a timeout.  ``early_s``:
        an attempt whose answer arrived broken ends once the link has been quiet that long
        (instead of waiting out the timeout) -- for idempotent reads only."""
        c = protocol.PROTO.command(cmd)
        payload = c.request.pack(fields)
        self.seq = (self.seq + 1) & 0xFF
        pkt = protocol.build_request(self.node, self.seq, c.id, payload)
        self.stats["requests"] += 1
        acting, sent = cmd in ACTING, False
        try:
            for attempt in range(retries + 1):
                if attempt:
                    self.stats["retries"] += 1
                t0 = time.monotonic()
                self.t.send(pkt)
                sent = True
                rsp = self._answer(c, t0 + self.timeout, early_s)
                if rsp is None:
                    continue
                self.last_answer_t = time.monotonic()
                self.last_rtt_s = self.last_answer_t - t0
                if rsp.status != protocol.PROTO.errors["ok"]:
                    raise BoardError(cmd, rsp.status)
                if acting:
                    self._record(cmd, 0)
                try:
                    return c.response.unpack(rsp.payload)
                except protocol.ProtocolError as e:
                    raise BoardError(cmd, -1) from e
        except TransportError:
            if acting and sent:  # it may have reached the board before the link failed
                self._record(cmd, 1)
            raise
        if acting:
            self._record(cmd, 1)
        raise BoardTimeout(
            f"no valid answer from node {self.node} on {self.t} to {cmd} "
            f"({retries + 1} attempts x {self.timeout:g} s; "
            f"{self.stats['bad_packets']} corrupted packets so far)"
        )

    def _answer(self, c, deadline: float, early_s: float | None):
        """The answer to the current seq before ``deadline``, or None."""
        broken_t: float | None = None
        while True:
            now = time.monotonic()
            left = deadline - now
            if broken_t is not None:
                assert early_s is not None  # broken_t is set only when ending early
                left = min(left, broken_t + early_s - now)
            if left <= 0:
                return None
            errors = self.t.stats["rx_errors"]
            # in slices when ending early: a CAN packet that lost a frame is dropped inside
            # the transport and shows only as an rx error
            raw = self.t.recv(left if early_s is None else min(left, 0.01))
            if early_s is not None and self.t.stats["rx_errors"] != errors:
                broken_t = time.monotonic()
            if raw is None:
                continue
            try:
                rsp = protocol.parse_response(raw)
            except protocol.ProtocolError:
                self.stats["bad_packets"] += 1
                if early_s is not None:
                    broken_t = time.monotonic()
                continue  # a corrupted answer: wait out this attempt (or its quiet tail), then repeat
            if rsp.node != self.node or rsp.seq != self.seq or rsp.cmd != c.id:
                self.stats["stale"] += 1  # a late answer to an earlier attempt
                continue
            return rsp

    def _record(self, cmd: str, k: int) -> None:
        self.outcome.setdefault(cmd, [0, 0])[k] += 1

    def may_have_acted(self) -> list[str]:
        """The state-changing requests the board may have executed, e.g. ``["capture_arm
        answered", "motion_start sent without an answer"]`` (empty: it did not act)."""
        return describe_outcome(self.outcome)

    # --- commands ---------------------------------------------------------------------
    def identify(self) -> dict:
        """The board's identify; :class:`VersionMismatch` when it speaks another protocol
        version (its layouts, the axis fields of protocol 4, would be misread)."""
        ident = self.request("identify")
        if ident["proto_version"] != protocol.PROTO.version:
            raise VersionMismatch(ident["proto_version"])
        return ident

    def reset(self, timeout: float = 5.0, poll_s: float = 0.05) -> dict:
        """Restart the board (refused while a motion runs: :class:`BoardError` busy) and wait
        until it answers again; returns its identify (the image the bootloader selected)."""
        self.request("reset", key=protocol.PROTO.reset_key)
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self.identify()
            except BoardTimeout:
                if time.monotonic() > deadline:
                    raise BoardTimeout(
                        f"node {self.node} on {self.t} did not answer within {timeout:g} s of its reset"
                    ) from None
                time.sleep(poll_s)

    def status(self, axis: int = 0) -> dict:
        """Time, capture state, link counters, and the motion and live signals of ``axis``."""
        s = self.request("status", axis=axis)
        s["t_us"] = s.pop("t_us_lo") | (s.pop("t_us_hi") << 32)
        return s

    def read_params(self, axis: int = 0) -> tuple[int | None, list[int]]:
        """(build_hash32, codes) of the whole table of ``axis`` (build_hash32 None: a board
        without parameters)."""
        n = self.identify()["n_params"]
        per = (protocol.PROTO.max_payload_response - protocol.PROTO.command("param_read").response.size) // 8
        codes: list[int] = []
        h: int | None = None
        for first in range(0, n, per):
            r = self.request("param_read", axis=axis, first=first, count=min(per, n - first))
            h = r["build_hash32"]
            codes += r["codes"]
        return h, codes

    def write_params(self, codes, build_hash32: int, first: int = 0, axis: int = 0) -> int:
        """Write ``codes`` (from index ``first``, into the table of ``axis``) made for a build of ``build_hash32``
        (:func:`~firmware_model.build.build_hash32`); refused here, before anything is
        sent, unless the board reports the same build hash."""
        ident = self.identify()
        if build_hash32 != ident["build_hash32"]:
            raise HashMismatch(
                f"parameter set of build hash {build_hash32:#010x} refused: the board on {self.t} "
                f"runs a build of hash {ident['build_hash32']:#010x} "
                f"(spec hash {ident['spec_hash32']:#010x})"
            )
        return self._param_write(codes, build_hash32, first, axis)

    def _param_write(self, codes, build_hash32: int, first: int, axis: int) -> int:
        return self.request(
            "param_write", build_hash32=build_hash32, axis=axis, first=first, count=len(codes), codes=list(codes)
        )["written"]

    def write_param_set(self, params, axis: int = 0) -> int:
        """Write a :class:`firmware_model.spec.params.Params` coefficient set under its build hash.
        Accepted by a board of the same build (same formats, tables, rates, sizes and FPGA
        codes): a set of a spec that differs only in runtime DSP gains retunes the board.
        Refused here (:class:`HashMismatch`, naming both hashes and what differs, as far as
        the host can tell) when the board's build hash differs."""
        ident = self.identify()
        if build_hash32(params) != ident["build_hash32"]:
            raise HashMismatch(
                f"parameter set of spec {Path(params.spec.path).name} "
                f"(build hash {build_hash32(params):#010x}, spec hash {params.spec_hash32:#010x}) "
                f"refused: the board on {self.t} runs a build of hash {ident['build_hash32']:#010x} "
                f"(spec hash {ident['spec_hash32']:#010x}); "
                f"differs: {'; '.join(self._build_differences(params, ident))}"
            )
        return self._param_write([c.code for c in params.coefs.values()], build_hash32(params), 0, axis)

    def _build_differences(self, params, ident: dict) -> list[str]:
        """What differs between the board's build and ``params``', as far as the host can tell:
        exactly (:func:`firmware_model.spec.params.build_diff`) when the board runs the build of the
        default spec; else from what the board reports (table size, loop rate, the FPGA codes
        of its table)."""
        from firmware_model.build import build_diff, load_params

        try:
            ref = load_params()
        except Exception:  # noqa: BLE001 -- only a better message is lost
            ref = None
        if ref is not None and build_hash32(ref) == ident["build_hash32"]:
            diff = build_diff(ref, params)
            if diff:
                return [f"{d} (against the default spec {Path(ref.spec.path).name}, the board's build)" for d in diff]
        out = []
        if ident["n_params"] != len(params.coefs):
            out.append(f"parameter table: {ident['n_params']} parameters on the board, {len(params.coefs)} in the set")
        hz = params.spec["rates"]["velocity_loop_hz"]
        if ident["sample_hz"] != hz:
            out.append(f"rates: rates.velocity_loop_hz {hz} (board {ident['sample_hz']})")
        if ident["n_params"] == len(params.coefs):
            try:
                _h, board_codes = self.read_params()
            except (BoardError, BoardTimeout):
                board_codes = None
            if board_codes is not None:
                fpga = [c.name for c, b in zip(params.coefs.values(), board_codes) if not c.runtime and c.code != b]
                if fpga:
                    out.append(f"FPGA (build-time) codes: {', '.join(fpga)}")
        if not out:
            out.append("formats, tables or sizes (not reported by the board)")
        return out

    def start(self, mode: str, target_code: int, controller: str = "rcsmc", axis: int = 0, hold: int = 0) -> None:
        """Start a step of ``axis``; ``hold``: the torque held from its first step (iq_ref code)."""
        self.request(
            "motion_start",
            axis=axis,
            mode=MOTION_MODES[mode],
            controller=CONTROLLERS[controller],
            target=int(target_code),
            hold=int(hold),
        )

    def start_axes(self, mode: str, targets, controller: str = "rcsmc", holds=None) -> None:
        """Start a step of every axis in one period: ``targets[a]`` (codes) of axis a, holding
        ``holds[a]`` (iq_ref codes; default none); one of each per axis of the board."""
        holds = [0] * len(targets) if holds is None else holds
        self.request(
            "motion_start_axes",
            mode=MOTION_MODES[mode],
            controller=CONTROLLERS[controller],
            refs=[int(x) for x in targets] + [int(x) for x in holds],
        )

    def stop(self, axis: int = 0) -> None:
        self.request("motion_stop", axis=axis)

    def set_point(self, axis: int, theta_ref: int, omega_ref: int = 0) -> None:
        """A set-point of the running motion of ``axis`` (codes; no loop reset)."""
        self.request("motion_set", axis=axis, theta_ref=int(theta_ref), omega_ref=int(omega_ref))

    def set_points(self, refs) -> int:
        """Set-points of every axis in one period (``refs[a]``: theta_ref or omega_ref codes by
        axis a's motion; one per axis of the board); returns the board time (us) they took
        effect at: the control period they first act in."""
        r = self.request("motion_set_axes", refs=[int(x) for x in refs])
        return r["t_us_lo"] | (r["t_us_hi"] << 32)

    def arm(
        self,
        channels,
        trigger: str,
        level_code: int = 0,
        edge: str = "rising",
        pre_trigger: int = 0,
        length: int = 1000,
        decimation: int = 1,
    ) -> int:
        """Arm a capture of ``channels`` (names ``NAME`` or ``NAME@AXIS``, protocol.channel_id)."""
        ids = [protocol.channel_id(c) for c in channels]
        return self.request(
            "capture_arm",
            trig_channel=protocol.channel_id(trigger),
            edge=EDGES[edge],
            decimation=decimation,
            pre_trigger=pre_trigger,
            length=length,
            level=int(level_code),
            channels=bytes(ids),
        )["length"]

    def capture_status(self) -> dict:
        s = self.request("capture_status")
        s["trigger_t_us"] = s.pop("trigger_t_us_lo") | (s.pop("trigger_t_us_hi") << 32)
        s["state_name"] = CAPTURE_STATES.get(s["state"], "?")
        return s

    def wait_capture(self, timeout: float, poll_s: float = 0.02) -> dict:
        """Poll until the capture is done; a poll left unanswered is no news and is repeated
        until ``timeout`` s have passed (then the poll's :class:`BoardTimeout`)."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                s = self.capture_status()
            except BoardTimeout:
                if time.monotonic() > deadline:
                    raise
                continue
            if s["state"] == 3:
                return s
            if time.monotonic() > deadline:
                raise BoardTimeout(f"capture on {self.t} not done after {timeout:g} s (state {s['state_name']})")
            time.sleep(poll_s)

    def reconnect(self) -> bool:
        """Reopen the transport (a dropped link, a replugged adapter); False, after a short
        pause, while it cannot be opened yet."""
        try:
            self.t.reconnect()
        except TransportError:
            time.sleep(0.1)
            return False
        self.stats["reconnects"] += 1
        return True

    def read_capture(
        self, status: dict | None = None, partial: bytes = b"", link_loss_s: float | None = None
    ) -> Capture:
        """Read a done capture out in CRC-16-checked blocks, then check the CRC-32 of the whole.

        A lost or broken answer or a dropped link does not end the read: it goes on from the
        last good block (reopening the transport when the link dropped or stayed silent for one
        request's retries) until no block has come for ``link_loss_s`` s (default
        :attr:`link_loss_s`); then :class:`CaptureIncomplete` (where, and the bytes so far:
        ``partial=`` resumes there).  So a call returns at most ``link_loss_s`` plus one
        ``timeout`` after its last good block.

        The block size follows the link's error rate: halved after each failed attempt (at
        1e-3 faults per byte a 484-byte block is lost 40 % of the time, a 120-byte one 13 %),
        grown by a quarter after each good block, between :data:`MIN_BLOCK` and what one
        packet of the link holds; the next read starts from where this one ended.

        A whole that fails its CRC-32 (a block that passed its CRC-16 with wrong bytes) is read
        again from the start, up to :data:`CAPTURE_REREADS` times (``stats["capture_rereads"]``),
        before :class:`BoardError`."""
        s = status or self.capture_status()
        if s["state"] != 3:
            raise BoardError("capture_read", protocol.PROTO.errors["not_ready"])
        bound = self.link_loss_s if link_loss_s is None else link_loss_s
        total, chans = s["n_bytes"], list(s["channels"])
        top = protocol.PROTO.payload_response(self.t.bulk_packet) - protocol.PROTO.command("capture_read").response.size
        top -= top % 4
        for attempt in range(CAPTURE_REREADS + 1):
            data = self._read_blocks(total, top, partial if attempt == 0 else b"", bound)
            if protocol.crc32(data) == s["crc32"]:
                break
            # a block that passed its CRC-16 wrongly (a 2**-16 chance per broken packet, which
            # a noisy link sends by the hundred): read the whole capture again
            self.stats["capture_rereads"] += 1
        else:
            raise BoardError("capture_read (CRC-32 of the whole capture)", -1)
        words = np.frombuffer(bytes(data), dtype="<i4").reshape(-1, len(chans)).copy()
        return Capture(
            [protocol.channel_name(c) for c in chans],
            words,
            s["pre_trigger"],
            s["decimation"],
            s["sample_hz"],
            s["trigger_t_us"],
            s["crc32"],
        )

    def _read_blocks(self, total: int, top: int, partial: bytes, bound: float) -> bytes:
        """The capture's bytes from ``len(partial)`` to ``total``, each block CRC-16-checked
        (see :meth:`read_capture`)."""
        block = min(self.capture_block or top, top)
        # a broken answer ends its attempt once the link is quiet for the rest of a packet:
        # on half-duplex RS485 the host must not talk over the board's tail
        early = self.t.wire_s(self.t.bulk_packet) + 0.005
        data = bytearray(partial)
        last_good = last_reopen = time.monotonic()
        while len(data) < total:
            try:
                r = self._request("capture_read", {"offset": len(data), "max_len": block}, 0, early)
            except (BoardTimeout, TransportError) as e:
                now = time.monotonic()
                self.stats["retries"] += 1
                block = max(MIN_BLOCK, block // 8 * 4)
                self.capture_block = block
                if now - last_good > bound:
                    raise CaptureIncomplete(len(data), total, bytes(data), e, now - last_good, bound) from e
                if isinstance(e, TransportError) or now - last_reopen >= (self.retries + 1) * self.timeout:
                    self.reconnect()
                    last_reopen = time.monotonic()
                continue
            if r["offset"] != len(data) or r["n_bytes"] != total or not r["data"] or len(data) + len(r["data"]) > total:
                raise BoardError("capture_read", -1)
            data += r["data"]
            last_good = last_reopen = time.monotonic()
            block = min(top, (block + max(4, block // 4)) // 4 * 4)
            self.capture_block = block
        return bytes(data)

    def read_log(self, first: int = 0) -> list[dict]:
        out = []
        size = protocol.PROTO.log_entry.size
        while True:
            r = self.request("log_read", first=first)
            ents = r["entries"]
            for k in range(0, len(ents), size):
                e = protocol.PROTO.log_entry.unpack(ents[k : k + size])
                e["seq"] = r["first"] + k // size
                name, text = protocol.PROTO.events.get(e["event"], (f"event_{e['event']}", "{arg16} {arg}"))
                e["name"] = name
                e["text"] = text.format(**e)
                out.append(e)
            if r["next"] == r["first"]:
                return out
            first = r["next"]


def capture_to_trace(cap: Capture, params, meta: dict | None = None):
    """A :class:`firmware_model.sim.trace.Trace`: each channel scaled to its unit (``name``) and
    its code (``name_code``, the signal's code format, low ``shift`` bits dropped by the board);
    t = 0 at the trigger sample."""
    n = cap.words.shape[0]
    t = (np.arange(n) - cap.pre_trigger) * cap.decimation / cap.sample_hz
    codes = {
        name: cap.words[:, k].astype(np.int64) << protocol.channel_axis(name)[0].shift
        for k, name in enumerate(cap.channels)
    }
    m = {
        "source": "hil capture",
        "pre_trigger": cap.pre_trigger,
        "decimation": cap.decimation,
        "sample_hz": cap.sample_hz,
        "trigger_t_us": cap.trigger_t_us,
        "crc32": f"{cap.crc32:#010x}",
        "shifts": {c: protocol.channel_axis(c)[0].shift for c in cap.channels},
        **(meta or {}),
    }
    return channels_to_trace(t, codes, params, m)


def channels_to_trace(t, codes: dict, params, meta: dict):
    """A Trace of capture channels' whole codes (``codes``: channel name -> int64 array): each
    scaled to its unit (``name``) and as its code (``name_code``); a capture's and an XCP DAQ
    recording's alike."""
    from firmware_model.sim.trace import Trace

    sig, units = {}, {}
    for name, code in codes.items():
        ch = protocol.channel_axis(name)[0]
        sig[f"{name}_code"] = code
        units[f"{name}_code"] = f"code {params.signals[ch.signal].fmt}" if ch.signal else "code"
        if ch.signal:
            lsb = float(params.signals[ch.signal].fmt.lsb)
            base = params.spec["base"][ch.base] if ch.base else 1.0
            sig[name] = code * lsb * base
        else:
            sig[name] = code.astype(float)
        units[name] = ch.unit
    return Trace(t, sig, units, meta)
