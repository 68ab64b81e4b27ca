"""Optional fronts and the extras that install them: one clear error when an extra is missing.

The core install pulls none of Ray, TorchRL or BenchMARL; each front imports its library
through ``require`` so that a user without the extra is told what to install instead of
seeing a bare ``ModuleNotFoundError`` from deep inside a call.

    >>> require("numpy", "render").__name__
    'numpy'
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["MissingExtraError", "require"]


class MissingExtraError(ImportError):
    """An optional dependency of a front is not installed (the message names the extra)."""


def require(module: str, extra: str, what: str | None = None) -> ModuleType:
    """Import ``module``; if it (or one of its own imports) is missing, raise
    ``MissingExtraError`` naming ``pip install escort-env[extra]``. ``what``: the front that
    needs it, for the message (default: the module's name)."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as err:
        front = what or module
        raise MissingExtraError(
            f"{front} needs the optional dependency {module!r}, which is not installed ({err}); "
            f"install it with: pip install 'escort-env[{extra}]'  (from a checkout: pip install -e '.[{extra}]')"
        ) from err
