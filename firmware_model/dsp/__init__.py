"""Bit-true models of the DSP blocks (velocity and position loops), on
integer codes, vectorised over a batch.  One module and one class per block,
named as the C twin ``dsp_c/src/mc_<block>.c``:

    mc_power     T(e) = sgn(e)|e|**alpha from power_table (stateless)
    mc_ma_deriv  moving-average derivative of the speed error (Note 4)
    mc_eso       extended state observer, eq. (15)
    mc_rcsmc     RCSMC velocity controller, eqs. (33)-(34)
    mc_csmc      CSMC velocity controller, eq. (48)
    mc_vel_pi    PI velocity controller, eq. (49)
    mc_pos_pi    position PI

Each class: ``reset(batch) -> state`` (zeros), ``step(state, *inputs) ->
{output: codes}`` (updates ``state`` in place).  The discrete algorithms are
those of ``docs/algorithms.md``.  A class reads its coefficient codes from the
Params it is built with: ``_common.retuned(params, {name: code})`` gives the
Params of a runtime retune (the C blocks take the same codes as an
``mc_dsp_coefs_t``; ``uses_coefs`` says which blocks have any).
"""

from __future__ import annotations

from .mc_csmc import McCsmc, McCsmcState
from .mc_eso import McEso, McEsoState
from .mc_ma_deriv import McMaDeriv, McMaDerivState
from .mc_pos_pi import McPosPi, McPosPiState
from .mc_power import McPower
from .mc_rcsmc import McRcsmc, McRcsmcState
from .mc_vel_pi import McVelPi, McVelPiState

#: block name -> model class (the C twin is dsp_c/src/<name>.c)
BLOCKS = {c.name: c for c in (McPower, McMaDeriv, McEso, McRcsmc, McCsmc, McVelPi, McPosPi)}

__all__ = [
    "BLOCKS",
    "McCsmc",
    "McCsmcState",
    "McEso",
    "McEsoState",
    "McMaDeriv",
    "McMaDerivState",
    "McPosPi",
    "McPosPiState",
    "McPower",
    "McRcsmc",
    "McRcsmcState",
    "McVelPi",
    "McVelPiState",
]
