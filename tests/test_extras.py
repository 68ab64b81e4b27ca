"""The optional fronts stay optional: the core install names none of Ray, TorchRL or BenchMARL,
importing the package and its SB3 fronts loads none of them, and ``extras.require`` names the
extra to install when one is missing."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from escort_env.extras import MissingExtraError, require

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

ROOT = Path(__file__).resolve().parents[1]
HARNESS = ("ray", "torchrl", "tensordict", "benchmarl", "moviepy")


def _name(requirement: str) -> str:
    return re.split(r"[\s\[<>=!~;]", requirement, maxsplit=1)[0].lower()


def test_the_core_install_pulls_no_harness():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = {_name(r) for r in project["dependencies"]}
    assert not core & set(HARNESS)
    extras = project["optional-dependencies"]
    for extra, library in (("rllib", "ray"), ("torchrl", "torchrl"), ("benchmarl", "benchmarl"), ("video", "moviepy")):
        assert library in {_name(r) for r in extras[extra]}, extra
    for extra in ("render", "train", "test"):  # what `make install` (the quick start) installs
        assert not {_name(r) for r in extras[extra]} & set(HARNESS), extra


def test_importing_the_package_loads_no_harness():
    code = (
        "import sys, escort_env, escort_env.fronts.parallel, escort_env.fronts.vector, escort_env.tools.cli, "
        "training.train, escort_env.fronts.residual; print(sorted(m for m in sys.modules if m.split('.')[0] in %r))"
        % (HARNESS,)
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_a_missing_extra_names_the_pip_command():
    with pytest.raises(MissingExtraError, match=r"pip install 'escort-env\[rllib\]'") as err:
        require("no_such_module_for_escort_env", "rllib", "escort-env train --engine rllib")
    assert "escort-env train --engine rllib" in str(err.value)
    assert isinstance(err.value, ImportError)  # callers that catch ImportError still do
