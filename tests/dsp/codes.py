"""The shipped spec's signal formats and code <-> real conversions of the DSP block tests."""

from __future__ import annotations

import numpy as np

from firmware_model.spec.params import default_params

P = default_params()
S = {k: v.fmt for k, v in P.signals.items()}


def code(x, fmt):
    return np.round(np.asarray(x, dtype=np.float64) * 2.0**fmt.f).astype(np.int64)


def real(c, fmt):
    return np.asarray(c, dtype=np.float64) * 2.0**-fmt.f


def cval(name):
    return P.coefs[name].value
