"""The axes of one DSP firmware build: a system's joints as parameter sets of one build, and the
generated ``mc_axes.h`` (the axis count and each axis's power-on parameter table).

One DSP runs every axis of a system (the paper's F28M35 runs six joints): one binary, so one set
of what a build fixes -- formats, tables, rates, sizes, FPGA codes (:func:`~.identity.build_hash`)
-- and per axis only the runtime DSP codes (its joint's gains and inertia).  A system whose axes
differ in what the build fixes is refused, naming the joint and the key.  A drive spec is a
one-axis system (:func:`~firmware_model.spec.system.load_system`): its header equals the
defaults of ``mc_params.h``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from firmware_model import __version__
from firmware_model.build.accept import accept
from firmware_model.build.identity import build_diff, build_hash, build_hash32
from firmware_model.spec.params import Params
from firmware_model.spec.schema import SpecError
from firmware_model.spec.system import System, drive_system, load_system

__all__ = [
    "AXES_HEADER",
    "MAX_AXES",
    "SystemBuild",
    "drive_build",
    "firmware_headers",
    "load_system_build",
    "render_axes_c",
    "replicated",
    "system_build",
]

AXES_HEADER = Path("dsp_c/include/mc_axes.h")
#: What the firmware's one DSP runs (mc_fw.c refuses more at compile time): the paper's six joints.
MAX_AXES = 6


@dataclass(frozen=True)
class SystemBuild:
    """A system accepted for one firmware build: ``drive`` (the Params ``mc_params.h`` is
    generated from) and ``axes`` (each joint's Params, base to wrist), all of one build hash."""

    system: System
    drive: Params
    axes: tuple[Params, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.system.joints)

    @property
    def build_hash32(self) -> int:
        return build_hash32(self.drive)


def system_build(system: System) -> SystemBuild:
    """Each joint's Params (:func:`~.accept.accept`), checked to be of the drive's build: a joint
    whose spec the build's formats cannot hold, or that differs in what the build fixes (an FPGA
    code, a table, a rate, a format), is a :class:`SpecError` naming the joint and the key."""
    if not 1 <= system.axes <= MAX_AXES:
        raise SpecError(system.path, "system.axes", f"{system.axes} axes: one DSP runs 1 .. {MAX_AXES}")
    drive = accept(system.drive)
    axes = []
    for k, joint in enumerate(system.joints):
        p = accept(joint.spec)  # a SpecError names the joint (its spec path) and the key
        diff = build_diff(drive, p)
        if diff:
            raise SpecError(
                system.path,
                f"joint[{k + 1}]",
                f"joint {joint.name!r} differs from the drive {Path(system.drive.path).name} in what the "
                f"firmware build fixes ({'; '.join(diff)}): one DSP build runs every axis, only runtime DSP "
                "gains may differ",
            )
        axes.append(p)
    return SystemBuild(system, drive, tuple(axes))


def load_system_build(path: str | Path | None = None) -> SystemBuild:
    """:func:`system_build` of the system (or drive) spec at ``path`` (default: the paper's drive,
    one axis -- the committed header's)."""
    from firmware_model.spec.schema import default_spec_path

    return system_build(load_system(path if path is not None else default_spec_path()))


def drive_build(params: Params) -> SystemBuild:
    """The one-axis build of ``params``'s drive spec (its power-on table the spec's codes; a
    retuned Params is the same build, its codes written at run time)."""
    return system_build(drive_system(params.spec))


def replicated(path: str | Path | None = None, axes: int = MAX_AXES) -> SystemBuild:
    """The drive spec at ``path`` (default: the paper's) on ``axes`` identical axes: a firmware of
    that many axes without a system file (the DSP budget: the cost per period does not depend
    on the gains)."""
    one = load_system_build(path)
    if len(one.axes) != 1:
        raise SpecError(one.system.path, "system", "a drive spec (one axis) expected")
    sy = one.system
    system = System(sy.path, sy.name, sy.drive, sy.joints * axes, None)
    return system_build(system)


def firmware_headers(sb: SystemBuild) -> dict[str, str]:
    """The generated C headers of ``sb``'s firmware, name -> text: mc_params.h (of its drive:
    the build every axis shares, a system's ``[formats]`` included) and mc_axes.h.  A build of
    them goes through :func:`firmware_model.verify.gcc.generated_include`."""
    from firmware_model.build.codegen import render_c

    return {"mc_params.h": render_c(sb.drive), "mc_axes.h": render_axes_c(sb)}


def regen_command(sb: SystemBuild) -> str:
    from firmware_model.spec.schema import default_spec_path

    path = Path(sb.system.path)
    return "hilkit gen" if path == default_spec_path() else f"hilkit gen --spec {path.name}"


def render_axes_c(sb: SystemBuild) -> str:
    """``mc_axes.h``: MC_AXES, the build hash the axes share (MC_AXES_BUILD_HASH32, checked
    against mc_params.h's by mc_fw.c) and MC_AXES_PARAMS, the initialiser of every axis's
    parameter table (MC_PROTO_PARAMS order: the Params' coefficient order), its codes from its
    joint's Params."""
    names = list(sb.drive.coefs)
    out = [
        "/*",
        " * mc_axes.h: the axes of the DSP firmware and each axis's power-on parameter table.",
        " *",
        f" * GENERATED by hilkit {__version__} from spec {Path(sb.system.path).name} -- DO NOT EDIT.",
        f" * Regenerate: {regen_command(sb)}   (check: hilkit gen --check)",
        f" * Build sha256: {build_hash(sb.drive)} (every axis's; mc_params.h must be of it)",
        " * Each axis's table holds its joint's codes (MC_PROTO_PARAMS order); the axes differ only",
        " * in runtime DSP codes.  A build of another system compiles against its own generated",
        " * headers (firmware_model.build.axes.firmware_headers, in the build directory).",
        " */",
        "#ifndef MC_AXES_H",
        "#define MC_AXES_H",
        "",
        "#include <stdint.h>",
        "",
        "/* Axes the firmware runs (mc_fw_t.axis[0 .. MC_AXES-1], stepped in that order). */",
        f"#define MC_AXES {sb.system.axes}u",
        "/* First 32 bits of the build sha256 the axes share (MC_PARAMS_BUILD_HASH32 of mc_params.h). */",
        f"#define MC_AXES_BUILD_HASH32 0x{sb.build_hash32:08x}u",
        "",
        "/* Initialiser of int64_t [MC_AXES][MC_PROTO_N_PARAMS]: axis k's table, MC_PROTO_PARAMS order. */",
        "#define MC_AXES_PARAMS \\",
        "    { \\",
    ]
    for k, (name, p) in enumerate(zip(sb.names, sb.axes)):
        out.append(f"        /* axis {k}: {name} (spec sha256 {p.spec_hash[:16]}...) */ \\")
        codes = [f"INT64_C({p.coefs[n].code})" for n in names]
        out.append("        { " + ", ".join(codes) + " }, \\")
    out += ["    }", "", "#endif /* MC_AXES_H */", ""]
    return "\n".join(out)
