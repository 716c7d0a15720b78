"""Tracing a block's step into straight-line scalar code.

A block model (:mod:`firmware_model.block`) is straight-line numpy code over a batch: the
fixed-point primitives of :mod:`firmware_model.mc_fix`, numpy ufuncs, ``np.where``,
``np.clip``, ``mc_fix.table_read`` of a table.  Run on :class:`Sym` values instead of arrays, the same
code -- the block's ``step`` and every primitive it calls, their rounding and overflow
included -- records each operation it performs as one line of Python on int64 scalars (one
element of the batch).  :mod:`.kernel` wraps those lines in a loop over the batch and compiles
it with numba.  Nothing here restates what a block or a primitive computes: the trace *is*
their code, run once with symbols.

What does not trace raises :class:`TraceError` naming the operation: Python control flow on
a traced value (``if x > 0``), an unsupported numpy function.  Formats, coefficients and
modes are Python values during the trace: their branches are taken once and vanish.
"""

from __future__ import annotations

from typing import Any

import numpy as np

Value = Any  # a Sym, a Rows, or a Python/numpy number (a constant)


class TraceError(TypeError):
    """A block step that does not trace (see the module doc)."""


class Program:
    """The lines of one traced step, their variables and the tables they index."""

    def __init__(self, probing: bool = False) -> None:
        self.lines: list[str] = []
        self.n = 0
        self.tables: list[np.ndarray] = []
        self._table_ids: dict[int, str] = {}
        #: range probes (a RangeMonitor's names, in the order met) written into ``P``, and the
        #: masks the values they record are under (a masked block step): see :meth:`probe`
        self.probing = probing
        self.probes: list[str] = []
        self.guards: list[Value] = []

    def probe(self, name: str, r_fmt, x: Value, saturating: bool) -> None:
        """What RangeMonitor.record does with a result, as a line: row ``name`` of ``P``
        (min, max, results, saturated, wrapped) updated where every guard holds."""
        if not self.probing:
            return
        if name not in self.probes:
            self.probes.append(name)
        k = self.probes.index(name)
        guard = " and ".join(f"({lit(g)[0]})" for g in self.guards) or "True"
        out, e = 3 if saturating else 4, lit(x)[0]
        self.lines.append(
            f"if {guard}: P[{k}, 0] = min(P[{k}, 0], {e}); P[{k}, 1] = max(P[{k}, 1], {e}); "
            f"P[{k}, 2] += 1; P[{k}, {out}] += 1 if ({e} < {r_fmt.min_code} or {e} > {r_fmt.max_code}) else 0"
        )

    def emit(self, expr: str, kind: str) -> Sym:
        name = f"v{self.n}"
        self.n += 1
        self.lines.append(f"{name} = {expr}")
        return Sym(self, name, kind)

    def table(self, arr: np.ndarray) -> str:
        if arr.ndim != 1 or arr.dtype.kind not in "iu":
            raise TraceError(f"np.take of a {arr.dtype} array of shape {arr.shape}: an integer table expected")
        key = id(arr)
        if key not in self._table_ids:
            self._table_ids[key] = f"T{len(self.tables)}"
            self.tables.append(np.ascontiguousarray(arr, dtype=np.int64))
        return self._table_ids[key]


def _int_literal(v: int) -> str:
    if not -(1 << 63) <= v < (1 << 63):
        raise TraceError(f"constant {v} outside int64")
    return repr(v)


def lit(x: Value) -> tuple[str, str]:
    """(expression, kind) of a value: kind 'i' int64, 'b' bool, 'f' float64."""
    if isinstance(x, Sym):
        return x.name, x.kind
    if isinstance(x, (bool, np.bool_)):
        return ("True" if x else "False"), "b"
    if isinstance(x, (int, np.integer)):
        return _int_literal(int(x)), "i"
    if isinstance(x, (float, np.floating)):
        return repr(float(x)), "f"
    if isinstance(x, np.ndarray) and x.ndim == 0:
        return lit(x.item())
    raise TraceError(f"a {type(x).__name__} in a traced expression (a batch array where a value was expected?)")


def _as_int(expr: str, kind: str) -> str:
    return f"np.int64({expr})" if kind == "b" else expr


_ARITH = {
    "add": "+",
    "subtract": "-",
    "multiply": "*",
    "floor_divide": "//",
    "remainder": "%",
    "right_shift": ">>",
    "left_shift": "<<",
}
_BITS = {"bitwise_and": "&", "bitwise_or": "|", "bitwise_xor": "^"}
_COMPARE = {"less": "<", "less_equal": "<=", "greater": ">", "greater_equal": ">=", "equal": "==", "not_equal": "!="}


def _program(*xs: Value) -> Program:
    for x in xs:
        if isinstance(x, Sym):
            return x.prog
        if isinstance(x, Rows):
            return x.prog
    raise TraceError("no traced value among the operands")


def binop(op: str, a: Value, b: Value) -> Sym:
    prog = _program(a, b)
    (ea, ka), (eb, kb) = lit(a), lit(b)
    if op in _COMPARE:
        return prog.emit(f"{ea} {_COMPARE[op]} {eb}", "b")
    if op in _BITS:
        if ka == kb == "b":
            return prog.emit(f"{ea} {_BITS[op]} {eb}", "b")
        return prog.emit(f"{_as_int(ea, ka)} {_BITS[op]} {_as_int(eb, kb)}", "i")
    if op in _ARITH:
        if "f" in (ka, kb):
            if op in ("right_shift", "left_shift", "remainder"):
                raise TraceError(f"{op} of a float")
            return prog.emit(f"{ea} {_ARITH[op]} {eb}", "f")
        if op in ("right_shift", "left_shift"):
            return _shift(prog, op, _as_int(ea, ka), _as_int(eb, kb), b)
        return prog.emit(f"{_as_int(ea, ka)} {_ARITH[op]} {_as_int(eb, kb)}", "i")
    if op in ("maximum", "minimum"):
        fn = "max" if op == "maximum" else "min"
        kind = "f" if "f" in (ka, kb) else "i"
        return prog.emit(f"{fn}({_as_int(ea, ka)}, {_as_int(eb, kb)})", kind)
    raise TraceError(f"numpy {op} is not traced")


def _shift(prog: Program, op: str, ea: str, eb: str, count: Value) -> Sym:
    """numpy's int64 shift, whose count may reach 64 or more (a wide format's rounding shifts
    by I + F): numpy then gives the sign (right) or 0 (left), where LLVM's shift is undefined."""
    if isinstance(count, Sym):
        if op == "right_shift":
            return prog.emit(f"{ea} >> min({eb}, 63)", "i")
        return prog.emit(f"({ea} << {eb}) if {eb} < 64 else 0", "i")
    n = int(count)
    if op == "right_shift":
        return prog.emit(f"{ea} >> {min(n, 63)}", "i")
    return prog.emit(f"{ea} << {n}" if n < 64 else "0", "i")


def unop(op: str, a: Sym) -> Sym | tuple[Sym, Sym]:
    e, k = lit(a)
    p = a.prog
    if op == "negative":
        return p.emit(f"-{_as_int(e, k)}", "f" if k == "f" else "i")
    if op == "absolute":
        return p.emit(f"abs({_as_int(e, k)})", "f" if k == "f" else "i")
    if op in ("invert", "logical_not"):
        return p.emit(f"not {e}", "b") if k == "b" else p.emit(f"~{e}", "i")
    if op == "sqrt":
        return p.emit(f"np.sqrt(np.float64({e}))", "f")
    if op == "floor":
        return p.emit(f"np.floor({e})", "f")
    if op == "frexp":
        pair = p.emit(f"math.frexp(np.float64({e}))", "pair")
        return p.emit(f"{pair.name}[0]", "f"), p.emit(f"np.int64({pair.name}[1])", "i")
    raise TraceError(f"numpy {op} is not traced")


def where(c: Value, a: Value, b: Value) -> Value:
    if isinstance(a, Rows) or isinstance(b, Rows):
        n = len(a) if isinstance(a, Rows) else len(b)
        rows = [where(c, a[j] if isinstance(a, Rows) else a, b[j] if isinstance(b, Rows) else b) for j in range(n)]
        return Rows(_program(c, a, b), rows)
    prog = _program(c, a, b)
    (ec, kc), (ea, ka), (eb, kb) = lit(c), lit(a), lit(b)
    cond = ec if kc == "b" else f"{ec} != 0"
    if ka == kb:
        return prog.emit(f"{ea} if {cond} else {eb}", ka)
    if "f" in (ka, kb):
        raise TraceError("np.where between a float and an integer")
    return prog.emit(f"{_as_int(ea, ka)} if {cond} else {_as_int(eb, kb)}", "i")


class Sym:
    """One traced int64 (or bool, or float64) value of a batch element."""

    __traced__ = True  # mc_fix.as_codes and the primitives pass it through
    __array_priority__ = 1000  # numpy defers its operators to ours
    ndim = 1

    __slots__ = ("prog", "name", "kind")

    def __init__(self, prog: Program, name: str, kind: str) -> None:
        self.prog, self.name, self.kind = prog, name, kind

    def __repr__(self) -> str:
        return f"Sym({self.name}: {self.kind})"

    # Python control flow on a traced value cannot be recorded
    def __bool__(self) -> bool:
        raise TraceError(f"Python control flow on a traced value ({self.name}): use np.where")

    def __index__(self) -> int:
        raise TraceError(f"a traced value ({self.name}) as an index: use mc_fix.table_read")

    def __len__(self) -> int:
        raise TraceError(f"len() of a traced value ({self.name})")

    def __add__(self, o):
        return binop("add", self, o)

    def __radd__(self, o):
        return binop("add", o, self)

    def __sub__(self, o):
        return binop("subtract", self, o)

    def __rsub__(self, o):
        return binop("subtract", o, self)

    def __mul__(self, o):
        return binop("multiply", self, o)

    def __rmul__(self, o):
        return binop("multiply", o, self)

    def __floordiv__(self, o):
        return binop("floor_divide", self, o)

    def __rfloordiv__(self, o):
        return binop("floor_divide", o, self)

    def __mod__(self, o):
        return binop("remainder", self, o)

    def __rmod__(self, o):
        return binop("remainder", o, self)

    def __rshift__(self, o):
        return binop("right_shift", self, o)

    def __rrshift__(self, o):
        return binop("right_shift", o, self)

    def __lshift__(self, o):
        return binop("left_shift", self, o)

    def __rlshift__(self, o):
        return binop("left_shift", o, self)

    def __and__(self, o):
        return binop("bitwise_and", self, o)

    def __rand__(self, o):
        return binop("bitwise_and", o, self)

    def __or__(self, o):
        return binop("bitwise_or", self, o)

    def __ror__(self, o):
        return binop("bitwise_or", o, self)

    def __xor__(self, o):
        return binop("bitwise_xor", self, o)

    def __rxor__(self, o):
        return binop("bitwise_xor", o, self)

    def __lt__(self, o):
        return binop("less", self, o)

    def __le__(self, o):
        return binop("less_equal", self, o)

    def __gt__(self, o):
        return binop("greater", self, o)

    def __ge__(self, o):
        return binop("greater_equal", self, o)

    def __eq__(self, o):
        return binop("equal", self, o)

    def __ne__(self, o):
        return binop("not_equal", self, o)

    __hash__ = None  # type: ignore[assignment]

    def __neg__(self):
        return unop("negative", self)

    def __abs__(self):
        return unop("absolute", self)

    def __invert__(self):
        return unop("invert", self)

    def astype(self, dtype) -> Sym:
        d = np.dtype(dtype)
        if d == np.int64:
            return self.prog.emit(f"np.int64({self.name})", "i") if self.kind != "i" else self
        if d == np.float64:
            return self.prog.emit(f"np.float64({self.name})", "f")
        if d == np.bool_:
            return self.prog.emit(f"{self.name} != 0", "b")
        raise TraceError(f"astype({d}) is not traced")

    def copy(self) -> Sym:
        return self

    def read(self, table: np.ndarray) -> Sym:
        """``table[self]`` (mc_fix.table_read)."""
        if self.kind != "i":
            raise TraceError("a table read at a non-integer index")
        return self.prog.emit(f"{self.prog.table(table)}[{self.name}]", "i")

    def __getitem__(self, key) -> Rows:
        if key == (None, slice(None)):  # x[None, :]: one row of a history
            return Rows(self.prog, [self])
        raise TraceError(f"indexing a traced value with {key!r}")

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs:
            raise TraceError(f"numpy {ufunc.__name__}.{method} with {sorted(kwargs)} is not traced")
        name = ufunc.__name__
        if len(inputs) == 1:
            return unop(name, inputs[0])
        if len(inputs) == 2:
            return binop(name, *inputs)
        raise TraceError(f"numpy {name} is not traced")

    def __array_function__(self, func, types, args, kwargs):
        return array_function(func, args, kwargs)


class Rows:
    """A traced history: a (rows, batch) state array as a list of per-row values."""

    __traced__ = True
    ndim = 2

    def __init__(self, prog: Program, rows: list[Value]) -> None:
        self.prog, self.rows = prog, list(rows)

    @property
    def shape(self) -> tuple[int, int]:
        return (len(self.rows), 1)

    def __iter__(self):
        return iter(self.rows)

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, key):
        if isinstance(key, slice):
            return Rows(self.prog, self.rows[key])
        if isinstance(key, (int, np.integer)):
            return self.rows[key]
        raise TraceError(f"indexing a traced history with {key!r}")

    def __setitem__(self, key, value) -> None:
        if isinstance(key, slice):
            new = value.rows if isinstance(value, Rows) else [value] * len(self.rows[key])
            idx = range(len(self.rows))[key]
            if len(new) != len(idx):
                raise TraceError("a history slice assigned from one of another length")
            for j, v in zip(idx, list(new)):
                self.rows[j] = v
        elif isinstance(key, (int, np.integer)):
            self.rows[key] = value
        else:
            raise TraceError(f"assigning a traced history at {key!r}")

    def __array_function__(self, func, types, args, kwargs):
        return array_function(func, args, kwargs)


def array_function(func, args, kwargs) -> Value:
    name = func.__name__
    if name == "where" and len(args) == 3 and not kwargs:
        return where(*args)
    if name == "clip" and len(args) == 3 and not kwargs:
        return binop("minimum", binop("maximum", args[0], args[1]), args[2])
    if name in ("ones_like", "zeros_like") and len(args) == 1 and not kwargs:
        return 1 if name == "ones_like" else 0
    if name == "concatenate" and len(args) == 1 and not kwargs:
        parts = args[0]
        if all(isinstance(p, Rows) for p in parts):
            return Rows(parts[0].prog, [r for p in parts for r in p.rows])
    raise TraceError(f"numpy {name} is not traced")
