"""Bit-true models of the DSP blocks (velocity and position loops), on
integer codes, vectorised over a batch.  One module and one class per block,
named as the C twin ``dsp_c/src/mc_<block>.c``; its state dataclass is named
as the C struct ``mc_<block>_t``:

    mc_power     T(e) = sgn(e)|e|**alpha from power_table (stateless)
    mc_ma_deriv  moving-average derivative of the speed error (Note 4)
    mc_eso       extended state observer, eq. (15)
    mc_rcsmc     RCSMC velocity controller, eqs. (33)-(34)
    mc_csmc      CSMC velocity controller, eq. (48)
    mc_vel_pi    PI velocity controller, eq. (49)
    mc_pos_pi    position PI

Every class follows the one block protocol (:mod:`firmware_model.block`):
``reset(batch) -> state`` (zeros), ``step(state, *inputs) -> outputs`` (a tuple
ordered like ``OUTPUTS``; updates ``state`` in place).  The discrete algorithms
are those of ``docs/algorithms.md``.  A class reads its coefficient codes from
the Params it is built with: ``_common.retuned(params, {name: code})`` gives the
Params of a runtime retune (the C blocks take the same codes as an
``mc_dsp_coefs_t``; ``USES_COEFS`` says which blocks have any).
"""

from __future__ import annotations

from ._common import DspBlock
from .mc_csmc import mc_csmc, mc_csmc_t
from .mc_eso import mc_eso, mc_eso_t
from .mc_ma_deriv import mc_ma_deriv, mc_ma_deriv_t
from .mc_pos_pi import mc_pos_pi, mc_pos_pi_t
from .mc_power import mc_power
from .mc_rcsmc import mc_rcsmc, mc_rcsmc_t
from .mc_vel_pi import mc_vel_pi, mc_vel_pi_t

#: block name -> model class (the C twin is dsp_c/src/<name>.c)
BLOCKS: dict[str, type[DspBlock]] = {
    c.name: c for c in (mc_power, mc_ma_deriv, mc_eso, mc_rcsmc, mc_csmc, mc_vel_pi, mc_pos_pi)
}

__all__ = [
    "BLOCKS",
    "DspBlock",
    "mc_csmc",
    "mc_csmc_t",
    "mc_eso",
    "mc_eso_t",
    "mc_ma_deriv",
    "mc_ma_deriv_t",
    "mc_pos_pi",
    "mc_pos_pi_t",
    "mc_power",
    "mc_rcsmc",
    "mc_rcsmc_t",
    "mc_vel_pi",
    "mc_vel_pi_t",
]
