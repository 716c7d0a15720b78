"""The firmware build of a spec: accepted by every block, what the build fixes and its hash,
the generated C header and VHDL package (:mod:`.codegen`)."""

from .accept import accept, check_blocks, load_params, load_spec
from .identity import (
    BUILD_PARTS,
    build_diff,
    build_hash,
    build_hash32,
    build_parts,
    build_sizes,
    canonical_build,
)

__all__ = ["BUILD_PARTS", "accept", "build_diff", "build_hash", "build_hash32", "build_parts", "build_sizes",
           "canonical_build", "check_blocks", "load_params", "load_spec"]
