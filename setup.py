"""Build hook: the wheel carries the firmware sources, so an installed hilkit can verify.

``hilkit verify c|vhdl`` and the cosim mode build ``dsp_c/`` with gcc and
``fpga_vhdl/`` with GHDL.  Those folders stay at the top of the checkout (the
layout fixes them there), outside the ``firmware_model`` package, so
``build_py`` copies them into the built package as ``firmware_model/dsp_c``
and ``firmware_model/fpga_vhdl``; ``firmware_model.verify.sources`` finds
them there, or beside the package in a checkout (an editable install copies
nothing).  Everything else is configured in pyproject.toml.
"""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

#: top-level folder -> the files of it the wheel carries
FIRMWARE_SOURCES = {
    "fpga_vhdl": ("*.vhd", "compile_order.txt"),
    "dsp_c": (
        "include/*.h",
        "src/*.c",
        "host/*.c",
        "host/*.h",
        "bsp/*.c",
        "bsp/*.h",
        "bsp/*/*.c",
        "bsp/*/*.h",
        "bsp/*/*.ld",
    ),
}


class BuildPyWithFirmwareSources(build_py):
    def run(self):
        super().run()
        if self.editable_mode:
            return
        root = Path(__file__).resolve().parent
        for folder, patterns in FIRMWARE_SOURCES.items():
            files = sorted({f for p in patterns for f in (root / folder).glob(p)})
            if not files:
                raise FileNotFoundError(f"{root / folder}: no {' or '.join(patterns)} to put in the wheel")
            for src in files:
                dst = Path(self.build_lib) / "firmware_model" / folder / src.relative_to(root / folder)
                self.mkpath(str(dst.parent))
                self.copy_file(str(src), str(dst))


setup(cmdclass={"build_py": BuildPyWithFirmwareSources})
