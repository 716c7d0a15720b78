"""One validation rule for every input surface: spec, scenario and bench files, command-line
options, traces, packets.

A value is finite, in its declared range and of its declared kind, or it is refused with one
line naming the file or option, the key and the reason, before anything acts.  The domains
(:class:`Real`, :class:`Int`, :class:`Str`) are the spec schema's; the same objects check a
TOML value (:func:`checked`) and a command-line option (:class:`Arg`), so the rule is written
once.  :class:`Parser` is the ``argparse`` parser of every hilkit command: a refused option is
one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: exit code of every refused input (spec, files, options): nothing was written or sent
EXIT_BAD_INPUT = 2


class InputError(Exception):
    """An input that cannot be used: ``where: key: reason`` (``where`` a file or an option)."""

    def __init__(self, where: str | Path, key: str, reason: str):
        self.file, self.key, self.reason = str(where), key, reason
        super().__init__(": ".join(x for x in (self.file, key, reason) if x))


# --- domains ---------------------------------------------------------------------------


class Domain:
    """The values an input may take: ``check(v)`` is the reason ``v`` is refused (None: it is
    accepted); ``parse(text)`` reads a command-line value into the domain."""

    def check(self, v: Any) -> str | None:
        raise NotImplementedError

    def convert(self, text: str) -> Any:
        """``text`` as the domain's kind of value (:class:`ValueError`: the reason)."""
        return text

    def parse(self, text: str) -> Any:
        v = self.convert(text)
        why = self.check(v)
        if why:
            raise ValueError(why)
        return v


@dataclass(frozen=True)
class Real(Domain):
    """A finite real number (TOML float or integer) with optional open/closed bounds."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None

    def check(self, v: Any) -> str | None:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return f"must be a number, got {type(v).__name__} {v!r}"
        if not math.isfinite(v):
            return f"must be finite, got {v!r}"
        for bound, ok, word in (
            (self.gt, lambda b: v > b, ">"),
            (self.ge, lambda b: v >= b, ">="),
            (self.lt, lambda b: v < b, "<"),
            (self.le, lambda b: v <= b, "<="),
        ):
            if bound is not None and not ok(bound):
                return f"must be {word} {bound:g}, got {v!r}"
        return None

    def convert(self, text: str) -> float:
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"must be a number, got {text!r}") from None


@dataclass(frozen=True)
class Int(Domain):
    """An integer with inclusive bounds."""

    ge: int | None = None
    le: int | None = None

    def check(self, v: Any) -> str | None:
        if isinstance(v, bool) or not isinstance(v, int):
            return f"must be an integer, got {type(v).__name__} {v!r}"
        if self.ge is not None and v < self.ge:
            return f"must be >= {self.ge}, got {v}"
        if self.le is not None and v > self.le:
            return f"must be <= {self.le}, got {v}"
        return None

    def convert(self, text: str) -> int:
        """An integer, also written as a whole float (``1e5``)."""
        try:
            return int(text, 10)
        except ValueError:
            try:
                f = float(text)
            except ValueError:
                f = math.nan
            if not math.isfinite(f) or f != int(f):
                raise ValueError(f"must be an integer, got {text!r}") from None
            return int(f)


@dataclass(frozen=True)
class Str(Domain):
    """A string (``nonempty``: at least one character that is not blank)."""

    nonempty: bool = False

    def check(self, v: Any) -> str | None:
        if not isinstance(v, str):
            return f"must be a string, got {type(v).__name__} {v!r}"
        if self.nonempty and not v.strip():
            return "must not be empty"
        return None


@dataclass(frozen=True)
class OneOf(Domain):
    """One of a fixed set of strings (a design choice named in words)."""

    choices: tuple[str, ...] = ()

    def check(self, v: Any) -> str | None:
        if not isinstance(v, str) or v not in self.choices:
            return f"must be one of {', '.join(map(repr, self.choices))}, got {v!r}"
        return None


def checked(where: str | Path, key: str, v: Any, domain: Domain):
    """``v`` if it lies in ``domain`` (a TOML integer is a real too), else :class:`InputError`."""
    why = domain.check(v)
    if why:
        raise InputError(where, key, why)
    return float(v) if isinstance(domain, Real) else v


def output_file(path: str | Path, option: str, suffixes: tuple[str, ...]) -> Path:
    """``path`` if a file can be written there: a known suffix (any if ``suffixes`` is empty), an
    existing writable folder, not a folder itself -- checked before a command acts, so that its
    result is not lost at the end."""
    p = Path(path)
    if suffixes and p.suffix not in suffixes:
        raise InputError(option, "", f"{p}: must end in {' or '.join(suffixes)}")
    if p.is_dir():
        raise InputError(option, "", f"{p}: is a folder")
    parent = p.parent
    if not parent.is_dir():
        raise InputError(option, "", f"{p}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise InputError(option, "", f"{p}: not writable")
    return p


def output_dir(path: str | Path, option: str) -> Path:
    """``path`` if a command can make (or fill) that folder: nothing but folders on its way and
    the nearest existing one writable -- checked before the command acts."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(option, "", f"{p}: exists and is not a folder")
    q = p.absolute()
    while not q.exists():
        q = q.parent
    if not q.is_dir():
        raise InputError(option, "", f"{p}: {q} is not a folder")
    if not os.access(q, os.W_OK | os.X_OK):
        raise InputError(option, "", f"{p}: {q} is not writable")
    return p


# --- command line ----------------------------------------------------------------------


class Arg:
    """An ``argparse`` type over a domain: ``add_argument("--timeout", type=Arg(Real(gt=0, le=3600)))``.

    The domain stays readable (``type.domain``), so a test can derive the values an option must
    refuse from the parser itself."""

    def __init__(self, domain: Domain):
        self.domain = domain
        self.__name__ = type(domain).__name__.lower()  # argparse names the type in its messages

    def __call__(self, text: str):
        try:
            return self.domain.parse(text)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    def __repr__(self) -> str:
        return f"Arg({self.domain!r})"


class Parser(argparse.ArgumentParser):
    """``argparse`` with the project's refusal: one line ``PROG: error: ...`` and exit 2 (usage
    stays one ``--help`` away)."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def refuse(prefix: str, err: Exception) -> int:
    """Print a refusal as one line and return the bad-input exit code."""
    print(f"{prefix}: {err}", file=sys.stderr)
    return EXIT_BAD_INPUT
