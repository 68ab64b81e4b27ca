"""The batched simulation core: vehicle model, rigidity graph, formations, obstacles, simulator.

Nothing here imports the rest of the project; the environments, the CLI and the baselines
stand on it.
"""

from .control.formation import Formation, make_formation
from .physics.dynamics import VehicleParams
from .physics.obstacles import Obstacle, ObstacleField
from .physics.sim import Sim
from .physics.state import InitialConditions, SimParams, SimState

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
