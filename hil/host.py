"""The host side of the bench protocol: :class:`Board`, a client over any :class:`Transport`.

Every request is answered or fails with an exception that says what and where:
:class:`BoardTimeout` (no valid answer within ``timeout`` s, after ``retries`` repeats of
the same seq -- bounded: at most ``(retries + 1) * timeout`` s), :class:`BoardError` (the
board answered with an error code), :class:`HashMismatch` (the host refuses to send a
parameter set made for another build: its build hash, over formats, tables, rates, sizes and
FPGA codes, is not the board's; runtime DSP gains may differ).  Corrupted answers (CRC, framing) are counted in
``stats`` and retried; the board answers a repeated seq from its reply cache, so a retry
never executes a command twice.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import protocol as P
from .transport import Transport


class BoardTimeout(TimeoutError):
    pass


class CaptureIncomplete(BoardTimeout):
    """A capture block stayed unanswered after the retries: which one, and the bytes read
    before it (``partial``), so the read resumes there (``read_capture(partial=...)``)."""

    def __init__(self, offset: int, total: int, partial: bytes, cause: BaseException):
        self.offset, self.total, self.partial = offset, total, partial
        super().__init__(f"capture_read: the block at offset {offset} of {total} bytes is missing ({cause}); "
                         f"{len(partial)} bytes read before it are kept (read_capture(partial=...) resumes)")


class BoardError(RuntimeError):
    def __init__(self, cmd: str, code: int):
        self.cmd, self.code, self.name = cmd, code, P.PROTO.error_name(code)
        super().__init__(f"board refused {cmd}: {self.name} (error {code})")


class HashMismatch(ValueError):
    pass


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

    def __init__(self, transport: Transport, node: int | None = None, timeout: float | None = None,
                 retries: int | None = None):
        self.t = transport
        self.node = P.PROTO.node_default if node is None else node
        self.timeout = P.PROTO.timeout_s if timeout is None else timeout
        self.retries = P.PROTO.retries if retries is None else retries
        # a random start: a new host process does not repeat the last one's (seq, packet),
        # which the board would answer from its reply cache
        self.seq = int.from_bytes(os.urandom(1), "little")
        self.stats = {"requests": 0, "retries": 0, "bad_packets": 0, "stale": 0}
        self.last_rtt_s = 0.0

    def close(self):
        self.t.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- the request/response engine ---------------------------------------------------
    def request(self, cmd: str, **fields) -> dict:
        c = P.PROTO.command(cmd)
        payload = c.request.pack(fields)
        self.seq = (self.seq + 1) & 0xFF
        pkt = P.build_request(self.node, self.seq, c.id, payload)
        self.stats["requests"] += 1
        for attempt in range(self.retries + 1):
            if attempt:
                self.stats["retries"] += 1
            t0 = time.monotonic()
            self.t.send(pkt)
            deadline = t0 + self.timeout
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                raw = self.t.recv(left)
                if raw is None:
                    break
                try:
                    rsp = P.parse_response(raw)
                except P.ProtocolError:
                    self.stats["bad_packets"] += 1
                    continue  # a corrupted answer: wait out this attempt, then repeat
                if rsp.node != self.node or rsp.seq != self.seq or rsp.cmd != c.id:
                    self.stats["stale"] += 1  # a late answer to an earlier attempt
                    continue
                self.last_rtt_s = time.monotonic() - t0
                if rsp.status != P.PROTO.errors["ok"]:
                    raise BoardError(cmd, rsp.status)
                try:
                    return c.response.unpack(rsp.payload)
                except P.ProtocolError as e:
                    raise BoardError(cmd, -1) from e
        raise BoardTimeout(f"no valid answer from node {self.node} on {self.t} to {cmd} "
                           f"({self.retries + 1} attempts x {self.timeout:g} s; "
                           f"{self.stats['bad_packets']} corrupted packets so far)")

    # --- commands ---------------------------------------------------------------------
    def identify(self) -> dict:
        return self.request("identify")

    def reset(self, timeout: float = 5.0, poll_s: float = 0.05) -> dict:
        """Restart the board (refused while a motion runs: :class:`BoardError` busy) and wait
        until it answers again; returns its identify (the image the bootloader selected)."""
        self.request("reset", key=P.PROTO.reset_key)
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self.identify()
            except BoardTimeout:
                if time.monotonic() > deadline:
                    raise BoardTimeout(f"node {self.node} on {self.t} did not answer within {timeout:g} s "
                                       "of its reset") from None
                time.sleep(poll_s)

    def status(self) -> dict:
        s = self.request("status")
        s["t_us"] = s.pop("t_us_lo") | (s.pop("t_us_hi") << 32)
        return s

    def read_params(self) -> tuple[int, list[int]]:
        """(build_hash32, codes) of the whole table."""
        n = self.identify()["n_params"]
        per = (P.PROTO.max_payload_response - P.PROTO.command("param_read").response.size) // 8
        codes, h = [], None
        for first in range(0, n, per):
            r = self.request("param_read", first=first, count=min(per, n - first))
            h = r["build_hash32"]
            codes += r["codes"]
        return h, codes

    def write_params(self, codes, build_hash32: int, first: int = 0) -> int:
        """Write ``codes`` (from index ``first``) made for a build of ``build_hash32``
        (:attr:`firmware_model.params.Params.build_hash32`); refused here, before anything is
        sent, unless the board reports the same build hash."""
        ident = self.identify()
        if build_hash32 != ident["build_hash32"]:
            raise HashMismatch(f"parameter set of build hash {build_hash32:#010x} refused: the board on {self.t} "
                               f"runs a build of hash {ident['build_hash32']:#010x} "
                               f"(spec hash {ident['spec_hash32']:#010x})")
        return self._param_write(codes, build_hash32, first)

    def _param_write(self, codes, build_hash32: int, first: int) -> int:
        return self.request("param_write", build_hash32=build_hash32, first=first, count=len(codes),
                            codes=list(codes))["written"]

    def write_param_set(self, params) -> int:
        """Write a :class:`firmware_model.params.Params` coefficient set under its build hash.
        Accepted by a board of the same build (same formats, tables, rates, sizes and FPGA
        codes): a set of a spec that differs only in runtime DSP gains retunes the board.
        Refused here (:class:`HashMismatch`, naming both hashes and what differs, as far as
        the host can tell) when the board's build hash differs."""
        ident = self.identify()
        if params.build_hash32 != ident["build_hash32"]:
            raise HashMismatch(f"parameter set of spec {Path(params.spec.path).name} "
                               f"(build hash {params.build_hash32:#010x}, spec hash {params.spec_hash32:#010x}) "
                               f"refused: the board on {self.t} runs a build of hash {ident['build_hash32']:#010x} "
                               f"(spec hash {ident['spec_hash32']:#010x}); "
                               f"differs: {'; '.join(self._build_differences(params, ident))}")
        return self._param_write([c.code for c in params.coefs.values()], params.build_hash32, 0)

    def _build_differences(self, params, ident: dict) -> list[str]:
        """What differs between the board's build and ``params``', as far as the host can tell:
        exactly (:func:`firmware_model.params.build_diff`) when the board runs the build of the
        default spec; else from what the board reports (table size, loop rate, the FPGA codes
        of its table)."""
        from firmware_model.params import build_diff, load_params

        try:
            ref = load_params()
        except Exception:  # noqa: BLE001 -- only a better message is lost
            ref = None
        if ref is not None and ref.build_hash32 == ident["build_hash32"]:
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

    def start(self, mode: str, target_code: int, controller: str = "rcsmc") -> None:
        self.request("motion_start", mode=MOTION_MODES[mode], controller=CONTROLLERS[controller],
                     target=int(target_code))

    def stop(self) -> None:
        self.request("motion_stop")

    def arm(self, channels, trigger: str, level_code: int = 0, edge: str = "rising", pre_trigger: int = 0,
            length: int = 1000, decimation: int = 1) -> int:
        ids = [P.PROTO.channels[c].id for c in channels]
        return self.request("capture_arm", trig_channel=P.PROTO.channels[trigger].id, edge=EDGES[edge],
                            decimation=decimation, pre_trigger=pre_trigger, length=length,
                            level=int(level_code), channels=bytes(ids))["length"]

    def capture_status(self) -> dict:
        s = self.request("capture_status")
        s["trigger_t_us"] = s.pop("trigger_t_us_lo") | (s.pop("trigger_t_us_hi") << 32)
        s["state_name"] = CAPTURE_STATES.get(s["state"], "?")
        return s

    def wait_capture(self, timeout: float, poll_s: float = 0.02) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            s = self.capture_status()
            if s["state"] == 3:
                return s
            if time.monotonic() > deadline:
                raise BoardTimeout(f"capture on {self.t} not done after {timeout:g} s (state {s['state_name']})")
            time.sleep(poll_s)

    def read_capture(self, status: dict | None = None, partial: bytes = b"") -> Capture:
        """Read a done capture out in CRC-16-checked blocks, then check its CRC-32.  A block
        still missing after the retries raises :class:`CaptureIncomplete` (its offset, the
        bytes so far); ``partial`` resumes a read from there."""
        s = status or self.capture_status()
        if s["state"] != 3:
            raise BoardError("capture_read", P.PROTO.errors["not_ready"])
        total, chans = s["n_bytes"], list(s["channels"])
        block = P.PROTO.payload_response(self.t.bulk_packet) - P.PROTO.command("capture_read").response.size
        block -= block % 4
        data = bytearray(partial)
        while len(data) < total:
            try:
                r = self.request("capture_read", offset=len(data), max_len=block)
            except BoardTimeout as e:
                raise CaptureIncomplete(len(data), total, bytes(data), e) from e
            if r["offset"] != len(data) or r["n_bytes"] != total or not r["data"]:
                raise BoardError("capture_read", -1)
            data += r["data"]
        if P.crc32(bytes(data)) != s["crc32"]:
            raise BoardError("capture_read (CRC-32 of the whole capture)", -1)
        words = np.frombuffer(bytes(data), dtype="<i4").reshape(-1, len(chans)).copy()
        names = {c.id: c.name for c in P.PROTO.channels.values()}
        return Capture([names[c] for c in chans], words, s["pre_trigger"], s["decimation"], s["sample_hz"],
                       s["trigger_t_us"], s["crc32"])

    def read_log(self, first: int = 0) -> list[dict]:
        out = []
        size = P.PROTO.log_entry.size
        while True:
            r = self.request("log_read", first=first)
            ents = r["entries"]
            for k in range(0, len(ents), size):
                e = P.PROTO.log_entry.unpack(ents[k:k + size])
                e["seq"] = r["first"] + k // size
                name, text = P.PROTO.events.get(e["event"], (f"event_{e['event']}", "{arg16} {arg}"))
                e["name"] = name
                e["text"] = text.format(**e)
                out.append(e)
            if r["next"] == r["first"]:
                return out
            first = r["next"]


def capture_to_trace(cap: Capture, params, meta: dict | None = None):
    """A :class:`firmware_model.trace.Trace`: each channel scaled to its unit (``name``) and
    its code (``name_code``, the signal's code format, low ``shift`` bits dropped by the board);
    t = 0 at the trigger sample."""
    from firmware_model.trace import Trace

    n = cap.words.shape[0]
    t = (np.arange(n) - cap.pre_trigger) * cap.decimation / cap.sample_hz
    sig, units = {}, {}
    for k, name in enumerate(cap.channels):
        ch = P.PROTO.channels[name]
        code = cap.words[:, k].astype(np.int64) << ch.shift
        sig[f"{name}_code"] = code
        units[f"{name}_code"] = f"code {params.signals[ch.signal].fmt}" if ch.signal else "code"
        if ch.signal:
            lsb = 2.0 ** -params.signals[ch.signal].fmt.f
            base = params.spec["base"][ch.base] if ch.base else 1.0
            sig[name] = code * lsb * base
        else:
            sig[name] = code.astype(float)
        units[name] = ch.unit
    m = {"source": "hil capture", "pre_trigger": cap.pre_trigger, "decimation": cap.decimation,
         "sample_hz": cap.sample_hz, "trigger_t_us": cap.trigger_t_us, "crc32": f"{cap.crc32:#010x}",
         "shifts": {c: P.PROTO.channels[c].shift for c in cap.channels}, **(meta or {})}
    return Trace(t, sig, units, m)
