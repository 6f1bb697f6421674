"""Plant simulator: a GVS (Cosserat) model of the N-module pneumatic arm with its sensors.

Interface for the co-simulation and the real-time plant process: ``Plant``, ``PlantConfig``
(plant.py), ``SensorReadings``/``SensorConfig``/``ChannelSpec`` (sensors.py), ``fit_cc``.
See docs/plant.md.
"""

from host.plant.actuation import ChamberParams
from host.plant.integrator import DivergenceError, IntegratorParams
from host.plant.plant import Energy, GroundTruth, Plant, PlantConfig
from host.plant.rod import HANGING, UPRIGHT, RodParams
from host.plant.sensors import ChannelSpec, SensorConfig, SensorReadings, fit_cc

__all__ = [
    "HANGING",
    "UPRIGHT",
    "ChamberParams",
    "ChannelSpec",
    "DivergenceError",
    "Energy",
    "GroundTruth",
    "IntegratorParams",
    "Plant",
    "PlantConfig",
    "RodParams",
    "SensorConfig",
    "SensorReadings",
    "fit_cc",
]
