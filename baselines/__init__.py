"""Analytic baseline policies over escort_env: the RG-SAPF expert and a random floor.

The paper's RG-APF is the same expert in a world whose planner is APF
(``--set planner.method=apf``, or ``escort-env run --policy rg-apf``): the planner belongs to
the scenario, not to the policy. ``make_expert`` builds any of them for a task.
"""

from .factory import make_expert
from .random_policy import RandomPolicy
from .rg_sapf import RGSAPFExpert, formation_reference

__all__ = ["RGSAPFExpert", "RandomPolicy", "formation_reference", "make_expert"]
