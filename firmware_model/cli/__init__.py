"""The ``hilkit`` command line: parse, call the library, print (one module per command group:
:mod:`.spec`, :mod:`.sim`, :mod:`.verify`, :mod:`.compare`, :mod:`.board`; :mod:`.hilkit` the
top parser)."""

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """``hilkit``: the console script's entry point (loads the command line on first use)."""
    from .hilkit import main as hilkit_main

    return hilkit_main(argv)
