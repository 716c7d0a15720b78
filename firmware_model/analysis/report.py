"""The report of a trace comparison (:mod:`.compare`): compare.json, one figure per signal and a
self-contained index.html (inline CSS and JS, the figures embedded), written atomically."""

from __future__ import annotations

import base64
import contextlib
import html
import io
import json
import math
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

from firmware_model.analysis.compare import COLUMNS, PLOT_POINTS, CompareResult, _fmt, _fmt_ms, skipped_text

__all__ = ["png_name", "write_report"]


def _envelope(t: np.ndarray, y: np.ndarray, n: int = PLOT_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """At most ~n points: per-bin min and max, so a one-sample error spike still shows."""
    if t.size <= n:
        return t, y
    edges = np.linspace(0, t.size, n // 2 + 1).astype(int)
    lo, hi = np.minimum.reduceat(y, edges[:-1]), np.maximum.reduceat(y, edges[:-1])
    return np.repeat(t[edges[:-1]], 2), np.column_stack([lo, hi]).ravel()


def _figure(result: CompareResult, name: str, a_label: str, b_label: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m, t_ms = result.metrics[name], result.t * 1e3
    a, b = result.a_values[name], result.b_values[name]
    fig, (top, bot) = plt.subplots(2, 1, sharex=True, figsize=(9, 5.2), height_ratios=[3, 2])
    for y, label, style in ((a, a_label, "-"), (b, b_label, "--")):
        top.plot(*_envelope(t_ms, y), style, drawstyle="steps-post", lw=1.1, label=label)
    top.set_ylabel(f"{name} [{m.unit}]" if m.unit else name)
    top.set_title(
        f"{name}: max |err| {_fmt(m.max_abs_err)} {m.unit} at {_fmt_ms(m.t_max_err)}, SQNR {_fmt(m.sqnr_db, '.1f')} dB",
        fontsize=10,
    )
    top.legend(loc="best", fontsize=8)
    bot.plot(*_envelope(t_ms, b - a), color="C3", drawstyle="steps-post", lw=1.0, label=f"{b_label} - {a_label}")
    if m.tol is not None:
        bot.axhspan(-m.tol, m.tol, color="C2", alpha=0.15, label=f"tolerance ±{m.tol:g}")
    if m.first_out_of_tol_s is not None:
        t1 = m.first_out_of_tol_s * 1e3
        bot.axvline(t1, color="k", ls=":", lw=1.0)
        bot.plot(
            [t1],
            [(b - a)[np.searchsorted(result.t, m.first_out_of_tol_s)]],
            "kx",
            label=f"first out of tol {t1:.4g} ms",
        )
    bot.set_ylabel(f"error [{m.unit}]" if m.unit else "error")
    bot.set_xlabel("t [ms]")
    bot.legend(loc="best", fontsize=8)
    for ax in (top, bot):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def png_name(signal: str) -> str:
    """File name of a signal's figure (characters unsafe in file names replaced)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", signal) + ".png"


_CSS = """body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:1000px;color:#222}
table{border-collapse:collapse;margin:.8em 0}td,th{border:1px solid #ccc;padding:.25em .6em}
th{background:#f2f2f2}#summary th{cursor:pointer}#summary td.n{text-align:right;font-variant-numeric:tabular-nums}
tr.bad td{background:#fde2e2}.muted{color:#666}img{max-width:100%}section{margin-top:1.5em}"""

# click a header to sort by it (numeric keys in data-v), click again to reverse
_JS = """document.querySelectorAll('#summary th').forEach((th,i)=>th.onclick=()=>{
const tb=th.closest('table').tBodies[0],r=[...tb.rows],d=th.dataset.d=th.dataset.d==='1'?'-1':'1';
const k=x=>{const v=x.cells[i].dataset.v;return isNaN(parseFloat(v))?v:parseFloat(v)};
r.sort((x,y)=>(k(x)>k(y)?1:k(x)<k(y)?-1:0)*d).forEach(x=>tb.appendChild(x))});"""

_META_KEYS = ("mode", "scenario", "controller", "implementation", "drive")


def _sort_key(v: float | str) -> str:
    """A cell's sort key as the inline script reads it (parseFloat knows "Infinity", not "inf")."""
    if isinstance(v, float) and math.isinf(v):
        return "Infinity" if v > 0 else "-Infinity"
    return str(v)


def _html(result: CompareResult, a_label: str, b_label: str, pngs: dict[str, bytes]) -> str:
    e = html.escape
    meta_rows = [
        ("file", result.a_path or "(in memory)", result.b_path or "(in memory)"),
        ("rate", f"{1e-3 / result.dt_a_s:.4g} kHz", f"{1e-3 / result.dt_b_s:.4g} kHz"),
    ]
    meta_rows += [
        (k, result.meta_a.get(k, "-"), result.meta_b.get(k, "-"))
        for k in _META_KEYS
        if k in result.meta_a or k in result.meta_b
    ]
    head = "".join(f"<tr><th>{e(k)}</th><td>{e(str(x))}</td><td>{e(str(y))}</td></tr>" for k, x, y in meta_rows)
    how = (
        f"estimated from {e(result.lead or '')} within ±{result.max_delay_s * 1e3:g} ms"
        if result.delay_mode == "auto"
        else "given"
    )
    facts = [
        f"B lags A by {result.delay_s * 1e6:.4g} µs ({how})",
        (
            f"compared at {result.grid.upper()}'s instants ({1e-3 / result.dt_compared_s:.4g} kHz), zero-order "
            f"hold, {result.t.size} samples, t = {result.t[0] * 1e3:.4g} .. {result.t[-1] * 1e3:.4g} ms"
        ),
    ]
    facts += [f"<b>warning:</b> {e(w)}" for w in result.warnings]
    if result.skipped:
        facts.append("skipped: " + e(skipped_text(result.skipped)))
    bad = result.out_of_tol
    facts.append(
        f"<b>out of tolerance: {', '.join(e(n) for n in bad)}</b>"
        if bad
        else "all signals within tolerance"
        if any(m.tol is not None for m in result.metrics.values())
        else "no tolerance given"
    )
    ths = "".join(f"<th>{e(c[0])}</th>" for c in COLUMNS)
    rows = []
    for m in result.metrics.values():
        cells = "".join(
            f'<td{" class=n" if i >= 2 else ""} data-v="{e(_sort_key(c[2](m)))}">'
            + (f'<a href="#sig-{e(m.name)}">{e(c[1](m))}</a>' if i == 0 else e(c[1](m)))
            + "</td>"
            for i, c in enumerate(COLUMNS)
        )
        rows.append(f"<tr{' class=bad' if m.out_of_tol else ''}>{cells}</tr>")
    figs = "".join(
        f'<section id="sig-{e(n)}"><h2>{e(n)}</h2><img alt="{e(n)}: {e(a_label)} and {e(b_label)}, error" '
        f'src="data:image/png;base64,{base64.b64encode(p).decode("ascii")}"></section>'
        for n, p in pngs.items()
    )
    title = f"{e(a_label)} vs {e(b_label)}"
    return (
        f"<!DOCTYPE html>\n<html lang=en><head><meta charset=utf-8><title>compare: {title}</title>"
        f"<style>{_CSS}</style></head><body>\n<h1>compare: {title}</h1>\n"
        f"<table><tr><th></th><th>A (reference): {e(a_label)}</th><th>B (under test): {e(b_label)}</th></tr>"
        f"{head}</table>\n<ul>{''.join(f'<li>{f}</li>' for f in facts)}</ul>\n"
        f"<table id=summary><thead><tr>{ths}</tr></thead><tbody>{''.join(rows)}</tbody></table>\n"
        f"<p class=muted>error = B - A; SQNR = 10 log10(sum A² / sum err²); err LSB = max abs err / "
        f"B's LSB; click a header to sort.</p>\n{figs}\n<script>{_JS}</script></body></html>\n"
    )


def write_report(result: CompareResult, out_dir: str | Path, a_label: str = "A", b_label: str = "B") -> Path:
    """Write compare.json, one ``<signal>.png`` per signal and a self-contained index.html; return its path.

    Every file is rendered before anything is written, and a new folder appears whole (it is
    filled beside ``out_dir`` under a hidden name and renamed), so a failure leaves no empty or
    partial report; into an existing folder each file is replaced atomically."""
    out = Path(out_dir)
    pngs = {n: _figure(result, n, a_label, b_label) for n in result.metrics}
    files = {
        "compare.json": (json.dumps(result.to_dict(a_label, b_label), indent=2) + "\n").encode("utf-8"),
        **{png_name(n): p for n, p in pngs.items()},
        "index.html": _html(result, a_label, b_label, pngs).encode("utf-8"),
    }
    if out.is_dir():
        for name, data in files.items():
            _replace(out / name, data)
        return out / "index.html"
    parent = out.absolute().parent
    made = [q for q in (parent, *parent.parents) if not q.exists()]
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    try:
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for q in made:  # the folders made on the way, innermost first
            with contextlib.suppress(OSError):
                q.rmdir()
        raise
    return out / "index.html"


def _replace(path: Path, data: bytes) -> None:
    """``path`` replaced by ``data`` in one rename (never a half-written file)."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
