"""Trace: every recorded signal of a run on one time axis, with units.

The simulator writes it; comparisons, plots and the HIL logs read it.  It
saves to ``.npz`` (lossless, with units and metadata) and to CSV (a header
row ``name [unit]``; metadata as ``# key: value`` comment lines).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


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

    @staticmethod
    def load(path: str | Path) -> Trace:
        path = Path(path)
        if path.suffix == ".csv":
            return Trace._load_csv(path)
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
