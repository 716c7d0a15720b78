"""Analysis of specs and traces: design checks of the gains (:mod:`.check`), the paper's
experiments and their metrics (:mod:`.experiments`), trace comparison (:mod:`.compare`) and its
report (:mod:`.report`), range analysis and format proposals (:mod:`.ranges`).  Names load on
first use.
"""

from __future__ import annotations

from firmware_model._lazy import exports

#: exported name -> submodule defining it
_API = {
    "report": "check",
    "run_paper": "experiments",
    "metrics": "experiments",
    "monte_carlo": "experiments",
    "compare": "compare",
    "write_report": "report",
    "CompareResult": "compare",
    "measure": "ranges",
    "propose": "ranges",
    "write_spec": "ranges",
}

__all__ = sorted(_API)
__getattr__, __dir__ = exports(__name__, _API)
