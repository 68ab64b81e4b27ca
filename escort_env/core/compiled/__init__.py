"""Compiled (numba) kernels for the loops that dominate an environment step.

Each kernel computes what one numpy function of ``core`` (or ``baselines``) computes, named in
its docstring; that numpy function stays the reference. It calls the kernel when ``enabled()``
and its inputs have the shapes the kernel handles, and otherwise runs its own numpy code.
``tests/test_compiled.py`` holds every kernel equal to its reference, from random and
adversarial inputs.

Why compiled code here: in these functions numpy builds many small temporaries per call,
(B, n, K, 3) arrays for a handful of numbers per scene at large B, and at B = 1 it pays its
per-call overhead (a few µs) hundreds of times per step. One loop over the scenes does the same
arithmetic in the same order without either cost.

The kernels are compiled on first use and cached on disk (``cache=True``). Set the environment
variable ``ESCORT_ENV_COMPILED=0`` before import (or call ``set_enabled(False)``, or use
``disabled()``) to run the numpy reference everywhere; without numba installed that is the
only path.
"""

from __future__ import annotations

from .contacts import period_contacts
from .control import adaptive_tick, tracking_input
from .elementwise import desired_velocity, saturate_finite, scaled_distances, wrap_angles
from .formation import formation_reference
from .geometry import (
    edge_columns,
    edge_deviation,
    observe,
    obstacle_clearance,
    obstacle_distance,
    vehicle_gaps,
)
from .hull import inside_hull
from .outcome import step_outcome
from .physics import exact_period, hand_kinematics, outside_envelope
from .planning import planner_step, scale_step
from .reward import agent_rewards, edge_sums
from .route import spiral_reference
from .switch import available, disabled, enabled, set_enabled

__all__ = [
    "available",
    "enabled",
    "set_enabled",
    "disabled",
    "inside_hull",
    "obstacle_distance",
    "obstacle_clearance",
    "observe",
    "vehicle_gaps",
    "period_contacts",
    "edge_deviation",
    "edge_columns",
    "formation_reference",
    "tracking_input",
    "adaptive_tick",
    "exact_period",
    "hand_kinematics",
    "outside_envelope",
    "planner_step",
    "scale_step",
    "edge_sums",
    "agent_rewards",
    "spiral_reference",
    "saturate_finite",
    "wrap_angles",
    "step_outcome",
    "scaled_distances",
    "desired_velocity",
]
