"""The float reference controllers: position PI, RCSMC, CSMC, velocity PI, ESO, current loop
and SVPWM in double precision (:mod:`.reference`)."""

from .reference import VELOCITY_CONTROLLERS, Csmc, Eso, Gains, Rcsmc, VelPi

__all__ = ["VELOCITY_CONTROLLERS", "Csmc", "Eso", "Gains", "Rcsmc", "VelPi"]
