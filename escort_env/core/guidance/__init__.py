"""Guidance: routes, the APF/SAPF waypoint planners (eq. 11-33) and the formation's scaling,
stepped together (``Guidance``).

The names of the former module ``escort_env.core.guidance`` are re-exported here."""

from .guidance import ExpertInput, Guidance, GuidanceOutput, ReconfigParams, Route, scale_filter_step, scaled_distances

__all__ = [
    "Route",
    "ReconfigParams",
    "GuidanceOutput",
    "Guidance",
    "ExpertInput",
    "scale_filter_step",
    "scaled_distances",
]
