"""The extra gcc warnings the C sources must also compile clean under (beyond the build's own
-Wall -Wextra -Werror): shadowing, qualifiers, prototypes, promotions, float compares."""

EXTRA_WARNINGS = [
    "-Wshadow",
    "-Wcast-qual",
    "-Wstrict-prototypes",
    "-Wundef",
    "-Wdouble-promotion",
    "-Wfloat-equal",
    "-Wmissing-prototypes",
    "-Wredundant-decls",
]
