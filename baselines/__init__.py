"""Analytic baseline policies (the RG-SAPF expert and the paper's RG-APF) over escort_env.core."""

from .apf import RGAPFExpert
from .random_policy import RandomPolicy
from .rg_sapf import RGSAPFExpert, formation_reference

__all__ = ["RGSAPFExpert", "RGAPFExpert", "RandomPolicy", "formation_reference"]
