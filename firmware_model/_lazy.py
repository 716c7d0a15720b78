"""Package exports loaded on first use (PEP 562), for the packages whose submodules pull in
heavy imports (numpy, toolchain drivers) that a caller of one name should not pay for."""

from __future__ import annotations

from importlib import import_module


def exports(package: str, api: dict[str, str]):
    """``(__getattr__, __dir__)`` for ``package`` whose name -> submodule map is ``api``."""

    def __getattr__(name: str):  # noqa: N807 -- the module attribute hook of PEP 562
        if name in api:
            value = getattr(import_module(f".{api[name]}", package), name)
            import_module(package).__dict__[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:  # noqa: N807 -- PEP 562
        return sorted(set(import_module(package).__dict__) | set(api))

    return __getattr__, __dir__
