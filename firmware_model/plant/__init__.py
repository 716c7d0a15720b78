"""The plant in float: the PMSM and its load, the inverter and the sensors (:mod:`.drive`)."""

from .drive import PlantParams, PmsmPlant, apply_period_batch, drive_plants, sense_batch

__all__ = ["PlantParams", "PmsmPlant", "apply_period_batch", "drive_plants", "sense_batch"]
