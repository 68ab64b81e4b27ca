"""The paper's RG-APF: the RG formation law with the traditional APF planner (eq. 11-14).

Same class as ``RGSAPFExpert``; only the planner it asks the guidance for differs.
"""

from __future__ import annotations

from .rg_sapf import RGSAPFExpert

__all__ = ["RGAPFExpert"]


class RGAPFExpert(RGSAPFExpert):
    """RG formation law (eq. 46) under the traditional APF planner."""

    planner_method = "apf"
