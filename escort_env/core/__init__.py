"""The batched simulation core: vehicle model, rigidity graph, formations, obstacles, simulator.

Nothing here imports the rest of the project; the environments, the CLI and the baselines
stand on it.
"""

from .dynamics import VehicleParams
from .formation import Formation, make_formation
from .obstacles import Obstacle, ObstacleField
from .sim import Sim
from .state import InitialConditions, SimParams, SimState

__all__ = [
    "VehicleParams",
    "Formation",
    "make_formation",
    "Obstacle",
    "ObstacleField",
    "InitialConditions",
    "Sim",
    "SimParams",
    "SimState",
]
