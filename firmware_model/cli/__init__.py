"""The ``hilkit`` command line: parse, call the library, print (one module per command group)."""

from .hilkit import main

__all__ = ["main"]
