"""Trace: every recorded signal of a run on one time axis, with units.

The simulator writes it; comparisons, plots and the HIL logs read it.  It
saves to ``.npz`` (lossless, with units and metadata), to CSV (a header
row ``name [unit]``; metadata as ``# key: value`` comment lines) and to ASAM
MDF 4 (``.mf4``, asammdf: what measurement tools read).

MF4: one channel group on the master channel ``t`` (s), each signal one channel with
its unit and its samples as they are (float64 stays float64, an integer code int64); a
code signal (unit ``code (S,I,F)``, as a capture's ``omega_code``) carries the linear
conversion ``value = code * 2**-F`` of its format, so a viewer shows the per-unit
value and a reader gets the codes back raw.  A batch signal (n, batch) is the channels
``name[0]`` ... ``name[batch-1]``; the metadata is JSON in the header comment.
"""

from __future__ import annotations

import csv
import json
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: the unit of a signal of integer codes: ``code (S,I,F)``
_CODE_UNIT = re.compile(r"^code \((\d+),(-?\d+),(\d+)\)$")


@dataclass
class Trace:
    """``t`` (s) and named signals of shape (n,) or (n, batch)."""

    t: np.ndarray
    signals: dict[str, np.ndarray]
    units: dict[str, str]
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def __contains__(self, name: str) -> bool:
        return name in self.signals

    @property
    def names(self) -> list[str]:
        return list(self.signals)

    def drive(self, k: int) -> Trace:
        """The trace of drive ``k`` of a batch."""
        sig = {n: (v[:, k] if v.ndim == 2 else v) for n, v in self.signals.items()}
        return Trace(self.t, sig, dict(self.units), {**self.meta, "drive": k})

    @staticmethod
    def concat(parts: list[Trace]) -> Trace:
        """One batch trace of the parts of a batch run in pieces (in drive order, each run with
        ``first`` = the drives before it): the trace the whole batch gives in one run."""
        head = parts[0]
        cols = {n: [p.signals[n].reshape(len(p.t), -1) for p in parts] for n in head.signals}
        batch = sum(int(p.meta.get("batch", 1)) for p in parts)
        sig = {n: (np.concatenate(v, axis=1) if batch > 1 else v[0][:, 0]) for n, v in cols.items()}
        meta = {k: v for k, v in head.meta.items() if k != "first"}
        meta["batch"] = batch
        if "plant_scales" in head.meta:
            meta["plant_scales"] = {
                k: [x for p in parts for x in p.meta["plant_scales"][k]] for k in head.meta["plant_scales"]
            }
        if "wall_s" in head.meta:
            meta["wall_s"] = sum(p.meta["wall_s"] for p in parts)
        return Trace(head.t, sig, dict(head.units), meta)

    # --- files -------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        path = Path(path)
        if path.suffix == ".csv":
            return self._save_csv(path)
        if path.suffix == ".mf4":
            return self._save_mf4(path)
        # values Any: the keyword names are signals, never savez_compressed's own allow_pickle
        arrays: dict[str, Any] = {"t": self.t, **{f"s_{n}": v for n, v in self.signals.items()}}
        np.savez_compressed(path, **arrays, _units=json.dumps(self.units), _meta=json.dumps(self.meta))
        return path if path.suffix == ".npz" else path.with_suffix(path.suffix + ".npz")

    def _save_csv(self, path: Path) -> Path:
        tr = self if all(v.ndim == 1 for v in self.signals.values()) else self.drive(0)
        cols = ["t"] + tr.names
        with open(path, "w", encoding="utf-8") as f:
            for k, v in tr.meta.items():
                f.write(f"# {k}: {json.dumps(v)}\n")
            # csv quoting: a unit may hold commas ("code (1,1,30)")
            csv.writer(f, lineterminator="\n").writerow(
                [f"{c} [{'s' if c == 't' else tr.units.get(c, '')}]" for c in cols]
            )
            data = np.column_stack([tr.t] + [tr.signals[n] for n in tr.names])
            np.savetxt(f, data, delimiter=",", fmt="%.17g")
        return path

    def _save_mf4(self, path: Path) -> Path:
        from asammdf import MDF, Signal

        sigs, batch = [], {}
        for name, v in self.signals.items():
            unit = self.units.get(name, "")
            m = _CODE_UNIT.match(unit)
            conv: dict[str, object] | None = (
                {"a": 2.0 ** -int(m.group(3)), "b": 0.0} if m and v.dtype.kind in "iu" else None
            )
            cols = [(name, v)] if v.ndim == 1 else [(f"{name}[{k}]", v[:, k]) for k in range(v.shape[1])]
            if v.ndim == 2:
                batch[name] = v.shape[1]
            for ch, x in cols:
                sigs.append(Signal(np.ascontiguousarray(x), self.t, name=ch, unit=unit, conversion=conv))
        mdf = MDF(version="4.10")
        if sigs:
            mdf.append(sigs, comment="hilkit trace")
        # which signals have a unit entry at all (a channel always has a unit string)
        with_unit = [n for n in self.names if n in self.units]
        mdf.header.comment = json.dumps(
            {"meta": self.meta, "names": self.names, "batch": batch, "with_unit": with_unit}
        )
        mdf.save(path, overwrite=True, compression=2)
        mdf.close()
        return path

    @staticmethod
    def _load_mf4(path: Path) -> Trace:
        from asammdf import MDF

        try:
            mdf = MDF(path)
        except Exception as e:  # asammdf raises what its parser meets (MdfException, struct, index ...)
            raise ValueError(f"not an MF4 file ({type(e).__name__}: {e})") from None
        try:
            head = ET.fromstring(mdf.header.comment).findtext("TX") if mdf.header.comment.startswith("<") else None
            info = json.loads(head or mdf.header.comment)
            names, batch, with_unit = info["names"], info["batch"], set(info["with_unit"])
            chans = {}
            t = np.zeros(0)
            for ch in mdf.iter_channels(raw=True):
                chans[ch.name] = ch
                t = ch.timestamps
            sig, units = {}, {}
            for name in names:
                if name in batch:
                    cols = [chans[f"{name}[{k}]"] for k in range(batch[name])]
                    sig[name], unit = np.stack([c.samples for c in cols], axis=1), cols[0].unit
                else:
                    sig[name], unit = chans[name].samples, chans[name].unit
                if name in with_unit:
                    units[name] = unit
        except (ET.ParseError, json.JSONDecodeError, TypeError, KeyError) as e:
            raise ValueError(f"not a hilkit MF4 trace ({type(e).__name__}: {e})") from None
        finally:
            mdf.close()
        return Trace(np.asarray(t, dtype=np.float64), sig, units, info["meta"])

    @staticmethod
    def load(path: str | Path) -> Trace:
        path = Path(path)
        if path.suffix == ".csv":
            return Trace._load_csv(path)
        if path.suffix == ".mf4":
            return Trace._load_mf4(path)
        with np.load(path, allow_pickle=False) as z:
            units = json.loads(str(z["_units"]))
            meta = json.loads(str(z["_meta"]))
            sig = {k[2:]: z[k] for k in z.files if k.startswith("s_")}
            return Trace(z["t"], sig, units, meta)

    @staticmethod
    def _load_csv(path: Path) -> Trace:
        meta, header, skip = {}, None, 1
        with open(path, encoding="utf-8") as f:
            for line in f:
                if line.startswith("# "):
                    skip += 1
                    k, _, v = line[2:].partition(": ")
                    meta[k] = json.loads(v)
                else:
                    header = line.rstrip("\n")
                    break
        if header is None:
            raise ValueError(f"{path}: no header row")
        names, units = [], {}
        for col in next(csv.reader([header])):
            name, _, unit = col.partition(" [")
            names.append(name)
            units[name] = unit.rstrip("]")
        data = np.loadtxt(path, delimiter=",", comments="#", skiprows=skip, ndmin=2)
        sig = {n: data[:, i] for i, n in enumerate(names) if n != "t"}
        units.pop("t", None)
        return Trace(data[:, 0], sig, units, meta)


def first_divergence(a: Trace, b: Trace) -> str | None:
    """None when every signal of ``a`` and ``b`` is identical (``==``, sample by
    sample), else where they first differ: time, period, signal and both values
    (the lock-step tests' report)."""
    if a.names != b.names:
        return f"signals differ: {sorted(set(a.names) ^ set(b.names))}"
    first = None
    for name in a.names:
        x, y = a[name], b[name]
        if x.shape != y.shape:
            return f"{name}: shapes {x.shape} vs {y.shape}"
        bad = np.flatnonzero((x != y).reshape(len(x), -1).any(axis=1))  # rows (a batch: any drive)
        if len(bad) and (first is None or bad[0] < first[0]):
            first = (bad[0], name, x[bad[0]], y[bad[0]])
    if first is None:
        return None
    k, name, x, y = first
    return f"first divergence at t = {a.t[k] * 1e3:.3f} ms (period {k}): {name} = {x!r} vs {y!r}"
