"""Tests of the optional fronts: skipped where their extra is not installed, except under
``make test`` (``ESCORT_ENV_REQUIRE_EXTRAS=1``), where a missing extra is a failure, so that CI
can never pass by skipping them."""

from __future__ import annotations

import importlib
import os
from types import ModuleType

import pytest

REQUIRED = os.environ.get("ESCORT_ENV_REQUIRE_EXTRAS") == "1"


def need(module: str) -> ModuleType:
    """``module``, imported; skip the calling test module when it is missing (fail under ``make test``)."""
    if REQUIRED:
        return importlib.import_module(module)
    return pytest.importorskip(module)
