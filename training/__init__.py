"""Training scripts: residual policies on top of the expert, and their evaluation."""

import escort_env  # noqa: F401 - installs the aliases of the modules that moved to escort_env.fronts (training.residual, ...)
