"""The drive spec and its codes: the TOML schema (:mod:`.schema`) and every coefficient and
table quantised once (:mod:`.params`) -- the single source of the Python model, the C and the
VHDL."""

from .params import COEFFICIENTS, TABLES, Coef, Derived, Params, Table, canonical, default_params, derive
from .schema import SCHEMA, Spec, SpecError, default_spec_path, load, validate

__all__ = [
    "COEFFICIENTS",
    "SCHEMA",
    "TABLES",
    "Coef",
    "Derived",
    "Params",
    "Spec",
    "SpecError",
    "Table",
    "canonical",
    "default_params",
    "default_spec_path",
    "derive",
    "load",
    "validate",
]
