"""``hilkit gen``, ``hilkit spec show`` and ``hilkit check``: the spec, its generated files and
its design checks."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from firmware_model.build import axes, codegen, load_params
from firmware_model.cli.options import add_spec
from firmware_model.inputs import Arg, InputError, Real, output_file
from firmware_model.spec.params import Params, canonical
from firmware_model.spec.schema import SCHEMA


def _targets(args) -> tuple[Path, Path, Path]:
    root = Path(args.root)
    c_out = Path(args.c_out) if args.c_out else root / codegen.C_HEADER
    v_out = Path(args.vhdl_out) if args.vhdl_out else root / codegen.VHDL_PACKAGE
    a_out = Path(args.axes_out) if args.axes_out else root / axes.AXES_HEADER
    for out, flag in ((c_out, "--c-out"), (v_out, "--vhdl-out"), (a_out, "--axes-out")):
        given = getattr(args, flag[2:].replace("-", "_"))
        try:
            output_file(out, flag if given else "--root", (out.suffix,))
        except InputError as e:
            raise InputError(e.file, "", f"{e.reason} (run from the project root, or give --root or {flag})") from None
    return c_out, v_out, a_out


def cmd_gen(args) -> int:
    sb = axes.load_system_build(args.spec)  # a drive spec: one axis; a system spec: its joints
    params = sb.drive
    c_out, v_out, a_out = _targets(args)
    files = [*codegen.render(params, c_out, v_out), codegen.Generated(a_out, axes.render_axes_c(sb))]
    if args.check:
        stale = [g.path for g in files if g.stale]
        for path in stale:
            print(f"stale: {path} (regenerate with: {axes.regen_command(sb)})", file=sys.stderr)
        if not stale:
            print(f"up to date: {c_out}, {v_out}, {a_out} (spec sha256 {params.spec_hash[:16]}...)")
        return 1 if stale else 0
    written = codegen.write(files)
    for g in files:
        print(f"{'wrote' if g.path in written else 'unchanged'}: {g.path}")
    return 0


def _show_text(params: Params) -> str:
    s, d = params.spec, params.derived
    lines = [f"spec: {s.path}", f"sha256: {params.spec_hash}", ""]
    for section, keys in SCHEMA.items():
        lines.append(f"[{section}]")
        for key, (_typ, unit, meaning) in keys.items():
            v = s[section][key]
            lines.append(f"  {key:22s} = {v!s:>14} {unit:10s} {meaning}")
        lines.append("")
    lines.append("[derived]")
    for name, value, unit in (
        ("ts_current", d.ts_current_s, "s"),
        ("ts_velocity", d.ts_velocity_s, "s"),
        ("ts_position", d.ts_position_s, "s"),
        ("i_base", d.i_base_a, "A"),
        ("v_base = vdc/sqrt(3)", d.v_base_v, "V"),
        ("w_base", d.w_base_rad_s, "rad/s"),
        ("g = p psi_f / J", d.g, "rad/s^2/A"),
        ("pwm half period", d.pwm_half_period_counts, "counts"),
    ):
        lines.append(f"  {name:22s} = {value:>14.6g} {unit}")
    lines += ["", "[formats.signals]   (S,I,F)    width  1.0 means"]
    for name, sig in s.signals.items():
        lines.append(f"  {name:16s} {str(sig.fmt):10s} {sig.fmt.width:5d}  {sig.one}")
    lines += [
        "",
        "[coefficients]      (S,I,F)             ideal                code             realised      error  unit",
    ]
    for c in params.coefs.values():
        lines.append(
            f"  {c.name:16s} {str(c.fmt):10s} {c.ideal:>16.9g} {c.code:>20d} {c.value:>20.10g} "
            f"{c.error:+10.2e}  {c.unit}"
        )
    lines += ["", "[tables]            (S,I,F)    entries  max error"]
    for t in params.tables.values():
        lines.append(f"  {t.name:16s} {str(t.fmt):10s} {len(t.codes):7d}  {t.max_error:.3g}   {t.doc}")
    return "\n".join(lines)


def cmd_spec_show(args) -> int:
    params = load_params(args.spec)
    if args.json:
        doc = json.loads(canonical(params.spec))
        doc["sha256"] = params.spec_hash
        doc["codes"] = {
            c.name: {
                "code": c.code,
                "sif": [c.fmt.s, c.fmt.i, c.fmt.f],
                "ideal": c.ideal,
                "value": c.value,
                "unit": c.unit,
            }
            for c in params.coefs.values()
        }
        print(json.dumps(doc, indent=2))
    else:
        print(_show_text(params))
    return 0


def cmd_check(args) -> int:
    from firmware_model.analysis import check
    from firmware_model.build import load_spec

    text, warnings = check.report(load_spec(args.spec), step_rpm=args.step_rpm)
    print(text)
    return 1 if (args.strict and warnings) else 0


def add_parser(sub) -> None:
    """Add ``gen``, ``spec`` and ``check`` to the ``hilkit`` subcommands ``sub``."""
    g = sub.add_parser(
        "gen",
        help="generate the C headers and VHDL package from the spec",
        description="Write dsp_c/include/mc_params.h, dsp_c/include/mc_axes.h and "
        "fpga_vhdl/mc_params_pkg.vhd from the spec (only files whose text changed are rewritten, "
        "atomically; a bad spec writes nothing).  A drive spec is one axis; a system spec "
        "(e.g. paper_manipulator.toml) gives one axis per joint, every joint of one build "
        "(only runtime DSP gains may differ), mc_params.h from its drive.",
    )
    g.add_argument(
        "--spec",
        metavar="FILE",
        type=Path,
        default=None,
        help="drive or system spec (TOML); default: the paper's drive (one axis)",
    )
    g.add_argument("--root", default=".", help="project root holding dsp_c/ and fpga_vhdl/ (default: .)")
    g.add_argument("--c-out", metavar="PATH", help=f"C header path (default: ROOT/{codegen.C_HEADER})")
    g.add_argument("--vhdl-out", metavar="PATH", help=f"VHDL package path (default: ROOT/{codegen.VHDL_PACKAGE})")
    g.add_argument("--axes-out", metavar="PATH", help=f"axes header path (default: ROOT/{axes.AXES_HEADER})")
    g.add_argument("--check", action="store_true", help="write nothing; exit 1 if a generated file is stale")
    g.set_defaults(func=cmd_gen)

    sp = sub.add_parser("spec", help="inspect a spec", description="Inspect a spec.")
    spsub = sp.add_subparsers(dest="spec_command", required=True, metavar="SUBCOMMAND")
    show = spsub.add_parser(
        "show",
        help="print the resolved spec with units and codes",
        description="Print the resolved spec: values with units, derived "
        "quantities, formats, and every coefficient's code.",
    )
    add_spec(show)
    show.add_argument("--json", action="store_true", help="machine-readable output")
    show.set_defaults(func=cmd_spec_show)

    ck = sub.add_parser(
        "check",
        help="stability and design checks of the spec's gains at its rates",
        description="Closed-loop poles and margins of each loop at its rate, the ESO poles "
        "(continuous and discretised), the sampled limit cycle of the terminal "
        "term and the finite-time bound of eq. (40), with warnings.",
    )
    add_spec(ck)
    ck.add_argument(
        "--step-rpm", type=Arg(Real(gt=0, le=1e6)), default=1000.0, help="error for the finite-time bound (rpm)"
    )
    ck.add_argument("--strict", action="store_true", help="exit 1 when there are warnings")
    ck.set_defaults(func=cmd_check)
