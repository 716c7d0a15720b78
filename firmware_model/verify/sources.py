"""Where the firmware sources the drivers build are: ``fpga_vhdl/`` and ``dsp_c/``.

An installed hilkit carries them inside the package (the wheel's build hook,
``setup.py``, copies the checkout's top-level folders to
``firmware_model/fpga_vhdl`` and ``firmware_model/dsp_c``); a source checkout
(an editable install) has them beside ``firmware_model/``.  The package's
copy is looked for first, then the checkout's.

:data:`CHECKOUT` is the checkout root, or None for an installed hilkit: the
build caches go to ``<checkout>/build/`` only in a checkout, never into
``site-packages``.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

#: the installed ``firmware_model`` package directory
PACKAGE = Path(str(resources.files("firmware_model")))
_ROOT = PACKAGE.parent


def _is_checkout(root: Path) -> bool:
    return (root / "pyproject.toml").is_file() and (root / "fpga_vhdl").is_dir() and (root / "dsp_c").is_dir()


#: the source checkout this firmware_model belongs to (None when installed)
CHECKOUT: Path | None = _ROOT if _is_checkout(_ROOT) else None


def _locate(name: str) -> Path:
    for d in (PACKAGE / name, _ROOT / name):
        if d.is_dir():
            return d
    # neither: keep the package's path, so that the error of whoever uses it names it
    return PACKAGE / name


#: VHDL entities, the generated package and compile_order.txt
FPGA_VHDL = _locate("fpga_vhdl")
#: the C99 firmware: include/ and src/
DSP_C = _locate("dsp_c")


def require(path: Path, what: str) -> Path:
    """The source folder ``path`` when it exists, else a RuntimeError naming
    where it was looked for and that ``what`` needs it."""
    if not path.exists():
        raise RuntimeError(
            f"{what}: {path.name}/ is neither in the installed package "
            f"({PACKAGE / path.name}) nor in a source checkout ({_ROOT / path.name})"
        )
    return path
