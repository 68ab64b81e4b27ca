"""Analytic baseline policies over escort_env: the RG-SAPF expert and a random floor.

The paper's RG-APF is the same expert in a world whose planner is APF
(``--set planner.method=apf``, or ``escort-env run --policy rg-apf``): the planner belongs to
the scenario, not to the policy. ``make_expert`` builds any of them for a task. The expert's law
lives in the simulation core (``escort_env.core.control.expert``, beside its compiled kernels)
and ``make_expert`` in ``escort_env.policy``, so that the package's own fronts (the residual
environment) can use them; this package is where users find them.
"""

# importing escort_env (below) installs the aliases of the modules that moved here from baselines
from escort_env.core.control.expert import RGSAPFExpert
from escort_env.core.control.formation_law import formation_reference
from escort_env.policy import make_expert

from .random_policy import RandomPolicy

__all__ = ["RGSAPFExpert", "RandomPolicy", "formation_reference", "make_expert"]
