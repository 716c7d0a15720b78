"""A block's traced step as a numba kernel over the batch, and the block protocol around it.

:func:`compile_block` traces ``model.step`` once (:mod:`.trace`), writes the lines into a
function that loops over the batch elements (state and inputs read per element, outputs and
the new state written back in place), and compiles it with numba.  The source is written to
the JIT cache (``$HILKIT_JIT_DIR``, else ``build/jit/`` in a checkout, else
``hilkit-jit-<uid>`` in the temporary directory) under the hash of its own text, and numba
caches the machine code beside it: a second process, or a second build of the same block with
the same spec, compiles nothing.

The state of a :class:`CompiledBlock` is the model's own (``model.reset(batch)``: the same
dataclasses and dicts of int64 arrays), updated in place; so the two can be stepped on one
state alternately, and the equality checks compare them leaf by leaf.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.block import Block
from firmware_model.mc_fix import monitoring
from firmware_model.verify.sources import CHECKOUT

from .trace import Program, Rows, Sym, TraceError, lit

#: what the generated source depends on besides itself: bump to recompile every kernel
KERNEL_FORMAT = 1


def jit_dir() -> Path:
    env = os.environ.get("HILKIT_JIT_DIR")
    if env:
        d = Path(env)
    elif CHECKOUT is not None and os.access(CHECKOUT, os.W_OK):
        d = CHECKOUT / "build" / "jit"
    else:
        d = Path(tempfile.gettempdir()) / f"hilkit-jit-{os.getuid() if hasattr(os, 'getuid') else 'user'}"
    d.mkdir(parents=True, exist_ok=True)
    return d


# --- the state as leaves --------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Leaf:
    path: tuple  # attribute names (dataclasses) and keys (dicts) from the state's root
    rows: int  # 0: a (batch,) array; N: a (N, batch) history
    dtype: np.dtype


def leaves(state: Any, path: tuple = ()) -> list[Leaf]:
    """The arrays of a state, in a fixed order (dataclass fields, dict insertion order)."""
    if state is None:
        return []
    if dataclasses.is_dataclass(state):
        return [x for f in dataclasses.fields(state) for x in leaves(getattr(state, f.name), (*path, f.name))]
    if isinstance(state, dict):
        return [x for k, v in state.items() for x in leaves(v, (*path, k))]
    a = np.asarray(state)
    if a.ndim == 1:
        return [Leaf(path, 0, a.dtype)]
    if a.ndim == 2:
        return [Leaf(path, a.shape[0], a.dtype)]
    raise TraceError(f"state leaf {'.'.join(map(str, path))} of shape {a.shape}")


def get(state: Any, path: tuple) -> Any:
    for p in path:
        state = state[p] if isinstance(state, dict) else getattr(state, p)
    return state


def put(state: Any, path: tuple, value: Any) -> None:
    parent = get(state, path[:-1])
    if isinstance(parent, dict):
        parent[path[-1]] = value
    else:
        setattr(parent, path[-1], value)


def symbolic_state(
    state: Any, prog: Program, layout: list[Leaf], loads: list[str], var: str = "s", arr: str = "L"
) -> Any:
    """A copy of ``state``'s structure with every leaf a traced load of element ``b`` (leaf j
    of array ``{arr}{j}`` into the variable ``{var}{j}``, ``{var}{j}_{row}`` for a history)."""

    def rebuild(s, path):
        if dataclasses.is_dataclass(s):
            return type(s)(**{f.name: rebuild(getattr(s, f.name), (*path, f.name)) for f in dataclasses.fields(s)})
        if isinstance(s, dict):
            return {k: rebuild(v, (*path, k)) for k, v in s.items()}
        j = [leaf.path for leaf in layout].index(path)
        kind = "b" if layout[j].dtype == np.bool_ else "i"
        if layout[j].rows == 0:
            loads.append(f"{var}{j} = {arr}{j}[b]")
            return Sym(prog, f"{var}{j}", kind)
        rows = []
        for r in range(layout[j].rows):
            loads.append(f"{var}{j}_{r} = {arr}{j}[{r}, b]")
            rows.append(Sym(prog, f"{var}{j}_{r}", kind))
        return Rows(prog, rows)

    return None if state is None else rebuild(state, ())


def store_line(target: str, value: Any, dtype: np.dtype) -> str:
    e, k = lit(value)
    if dtype == np.bool_:
        return f"{target} = {e}" if k == "b" else f"{target} = {e} != 0"
    if k == "f":
        raise TraceError(f"a float stored into {target}")
    return f"{target} = np.int64({e})" if k == "b" else f"{target} = {e}"


# --- generation -----------------------------------------------------------------------


@dataclasses.dataclass
class Kernel:
    source: str
    tables: list[np.ndarray]
    layout: list[Leaf]
    n_in: int
    n_out: int
    out_dtypes: list[np.dtype]


def primed_state(model: Block) -> Any:
    """A state of one element with every leaf the step uses: leaves a first step creates
    (mc_current_pi's "limited") exist from then on."""
    primed = model.reset(1)
    if model.STATEFUL:
        model.step(primed, *(np.zeros(1, np.int64) for _ in model.INPUTS))
    return primed


def full_reset(model: Block, layout: list[Leaf], batch: int) -> Any:
    """``model.reset(batch)`` with the leaves of ``layout`` a first step would add (zeros)."""
    st = model.reset(batch)
    have = {leaf.path for leaf in leaves(st)}
    for leaf in layout:
        if leaf.path not in have:
            put(st, leaf.path, np.zeros(batch if leaf.rows == 0 else (leaf.rows, batch), leaf.dtype))
    return st


def trace_block(model: Block) -> Kernel:
    """The kernel source of ``model.step`` (see the module doc)."""
    primed = primed_state(model)
    layout = leaves(primed)
    prog = Program()
    loads: list[str] = []
    st = symbolic_state(primed, prog, layout, loads)
    for k in range(len(model.INPUTS)):
        loads.append(f"x{k} = I{k}[b]")
    outs = model.step(st, *(Sym(prog, f"x{k}", "i") for k in range(len(model.INPUTS))))
    if not isinstance(outs, tuple) or len(outs) != len(model.OUTPUTS):
        raise TraceError(f"{model.name}.step returned {type(outs).__name__}, not a tuple like OUTPUTS")
    stores, out_dtypes = [], []
    for k, o in enumerate(outs):
        kind = lit(o)[1]
        out_dtypes.append(np.dtype(np.bool_) if kind == "b" else np.dtype(np.int64))
        stores.append(store_line(f"O{k}[b]", o, out_dtypes[-1]))
    for j, leaf in enumerate(layout):
        v = get(st, leaf.path)
        if leaf.rows == 0:
            stores.append(store_line(f"L{j}[b]", v, leaf.dtype))
        else:
            if not isinstance(v, Rows) or len(v) != leaf.rows:
                raise TraceError(f"state {'.'.join(map(str, leaf.path))}: a history of {leaf.rows} rows expected")
            stores += [store_line(f"L{j}[{r}, b]", v[r], leaf.dtype) for r in range(leaf.rows)]
    args = [f"T{t}" for t in range(len(prog.tables))]
    args += [f"L{j}" for j in range(len(layout))]
    args += [f"I{k}" for k in range(len(model.INPUTS))] + [f"O{k}" for k in range(len(outs))] + ["n"]
    body = [*loads, *prog.lines, *stores] or ["pass"]
    src = "\n".join(
        [
            f'"""{model.name}.step of hilkit\'s bit-true model, traced ({len(prog.lines)} operations)."""',
            "import math",
            "",
            "import numpy as np",
            "from numba import njit",
            "",
            "",
            '@njit(cache=True, nogil=True, error_model="numpy")',
            f"def kernel({', '.join(args)}):",
            "    for b in range(n):",
            *("        " + line for line in body),
            "",
        ]
    )
    return Kernel(src, prog.tables, layout, len(model.INPUTS), len(outs), out_dtypes)


def load_kernel(source: str):
    digest = hashlib.sha256(f"{KERNEL_FORMAT}\n{source}".encode()).hexdigest()[:20]
    path = jit_dir() / f"k_{digest}.py"
    if not path.exists():
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(source)
        os.replace(tmp, path)  # atomic: concurrent builders all see a complete file
    name = f"hilkit_jit_{digest}"
    mod = sys.modules.get(name)
    if mod is None:
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        sys.modules[name] = mod
    return mod.kernel


class CompiledBlock:
    """``model`` with its step compiled: the same protocol (name, INPUTS, OUTPUTS,
    STATEFUL, LATENCY, reset, step, run) and the same state objects."""

    def __init__(self, model: Block, kernel: Kernel | None = None) -> None:
        self.model = model
        self.name, self.INPUTS, self.OUTPUTS = model.name, model.INPUTS, model.OUTPUTS
        self.STATEFUL, self.LATENCY, self.params = model.STATEFUL, model.LATENCY, model.params
        self.kernel = kernel or trace_block(model)
        self._fn = load_kernel(self.kernel.source)
        if hasattr(model, "state_words"):  # mc_current_loop's named state words (same state objects)
            self.state_words = model.state_words

    def reset(self, batch: int) -> Any:
        return full_reset(self.model, self.kernel.layout, batch)

    def step(self, state: Any, *inputs: Any) -> tuple:
        if monitoring():  # its values never pass through mc_fix: the monitor would see nothing
            raise RuntimeError(f"{self.name}: a range monitor is active; it records the numpy engine only")
        if len(inputs) != self.kernel.n_in:
            raise TypeError(f"{self.name}: {len(inputs)} inputs, {self.kernel.n_in} expected")
        arrays = [np.asarray(x, dtype=np.int64) for x in inputs]
        ls = [get(state, leaf.path) for leaf in self.kernel.layout]
        n = max([a.shape[-1] if a.ndim else 1 for a in arrays + ls] or [1])
        ins = [np.ascontiguousarray(np.broadcast_to(a, (n,))) for a in arrays]
        for leaf, a in zip(self.kernel.layout, ls):
            want = (n,) if leaf.rows == 0 else (leaf.rows, n)
            if not (isinstance(a, np.ndarray) and a.shape == want and a.dtype == leaf.dtype and a.flags.c_contiguous):
                raise ValueError(
                    f"{self.name}: state {'.'.join(map(str, leaf.path))} is not a {leaf.dtype} {want} array"
                )
        outs = [np.empty(n, d) for d in self.kernel.out_dtypes]
        self._fn(*self.kernel.tables, *ls, *ins, *outs, n)
        return tuple(outs)

    def __call__(self, *inputs: Any) -> tuple:
        if self.STATEFUL:
            raise TypeError(f"{self.name} is stateful: call step(state, ...)")
        return self.step(None, *inputs)

    def fmt(self, name: str):
        return self.model.fmt(name)

    in_fmts, out_fmts = Block.in_fmts, Block.out_fmts
    run, run_sequences = Block.run, Block.run_sequences


def compile_block(model: Block) -> CompiledBlock:
    """``model`` compiled (see the module doc)."""
    return CompiledBlock(model)
