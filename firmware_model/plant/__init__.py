"""The plant in float: the PMSM and its load, the inverter and the sensors (:mod:`.drive`); the
manipulator arm's rigid-body dynamics on pinocchio (:mod:`.arm`, imported where it is used)."""

from .drive import PlantParams, PmsmPlant, apply_period_batch, drive_plants, sense_batch

__all__ = ["PlantParams", "PmsmPlant", "apply_period_batch", "drive_plants", "sense_batch"]
