"""Compiled (numba) kernels for the loops that dominate an environment step.

Each kernel computes what one numpy function of the core computes; that function is its
reference and the spec. The pair is declared once, at the reference, with
``@dispatch.accelerated(kernel, eligible=...)``: the decorated function calls the kernel when
the kernels are on and the arguments are eligible, and its own numpy code otherwise. Nothing
outside ``escort_env.core`` calls a kernel. ``tests/test_compiled.py`` and
``tests/test_compiled_step.py`` hold every kernel to its reference, from random and adversarial
inputs, and prove with ``trace()`` that the kernel ran.

The modules by job: ``dispatch`` (the switch, the declaration, the trace), ``rows`` (splitting
a kernel's rows over threads), ``team`` (our worker threads), ``arrays`` (inputs laid out for a
kernel, constants, per-configuration tables), ``jit_options`` (the compile options); the rest
hold the kernels, by subject.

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
from .dispatch import REGISTRY, Trace, accelerated, available, disabled, enabled, set_enabled, trace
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

__all__ = [
    "available",
    "enabled",
    "set_enabled",
    "disabled",
    "accelerated",
    "trace",
    "Trace",
    "REGISTRY",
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
