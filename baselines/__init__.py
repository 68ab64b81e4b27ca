"""Analytic baseline policies (the RG-SAPF expert and the paper's RG-APF) over escort_env.core."""
