"""Collection for the whole tree (``--doctest-modules`` imports every module of the packages):
the modules of an optional front are left out where its extra is not installed, except under
``make test`` (``ESCORT_ENV_REQUIRE_EXTRAS=1``), where they must import."""

from __future__ import annotations

import importlib.util

from tests.extras import REQUIRED

# module file -> the library its extra installs
_OPTIONAL = {
    "escort_env/fronts/torchrl.py": "torchrl",
    "escort_env/fronts/benchmarl.py": "benchmarl",
    "training/rllib.py": "ray",
    "training/rllib_env.py": "ray",
}

collect_ignore = [
    path for path, library in _OPTIONAL.items() if not REQUIRED and importlib.util.find_spec(library) is None
]
