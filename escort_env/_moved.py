"""Where the modules of the flat layout went (this release put them in layers: ``core/physics``,
``core/control``, ``core/guidance``, ``core/sensing``, ``core/rules``, ``task``, ``fronts``,
``tools``). Importing an old name still works for one release: it gives the module at its new
place, with a ``DeprecationWarning`` that names it."""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

__all__ = ["MOVED", "install"]

#: old module name -> new module name
MOVED: dict[str, str] = {
    "escort_env.core.dynamics": "escort_env.core.physics.dynamics",
    "escort_env.core.integrate": "escort_env.core.physics.integrate",
    "escort_env.core.exact": "escort_env.core.physics.exact",
    "escort_env.core.contacts": "escort_env.core.physics.contacts",
    "escort_env.core.state": "escort_env.core.physics.state",
    "escort_env.core.sim": "escort_env.core.physics.sim",
    "escort_env.core.obstacles": "escort_env.core.physics.obstacles",
    "escort_env.core.rigidity": "escort_env.core.control.rigidity",
    "escort_env.core.formation": "escort_env.core.control.formation",
    "escort_env.core.formation_law": "escort_env.core.control.formation_law",
    "escort_env.core.adaptive": "escort_env.core.control.adaptive",
    "escort_env.core.actuation": "escort_env.core.control.actuation",
    "escort_env.core.target": "escort_env.core.control.target",
    "escort_env.core.planner": "escort_env.core.guidance.planner",
    "escort_env.core.estimation": "escort_env.core.sensing.estimation",
    "escort_env.core.messages": "escort_env.core.sensing.messages",
    "escort_env.core.disturbances": "escort_env.core.sensing.disturbances",
    "escort_env.core.predicates": "escort_env.core.rules.predicates",
    "escort_env.core.reward": "escort_env.core.rules.reward",
    "escort_env.core.observation": "escort_env.core.rules.observation",
    "escort_env.core.metrics": "escort_env.core.rules.metrics",
    "escort_env.spec": "escort_env.task.spec",
    "escort_env.history": "escort_env.task.history",
    "escort_env.parallel": "escort_env.fronts.parallel",
    "escort_env.vector": "escort_env.fronts.vector",
    "escort_env.torchrl": "escort_env.fronts.torchrl",
    "escort_env.benchmarl": "escort_env.fronts.benchmarl",
    "escort_env.cli": "escort_env.tools.cli",
    "escort_env.bench": "escort_env.tools.bench",
    "escort_env.bench_engines": "escort_env.tools.bench_engines",
    "escort_env.robustness": "escort_env.tools.robustness",
    "escort_env.render": "escort_env.fronts.render",
    "escort_env.episode": "escort_env.tools.episode",
    # the expert's law beside its kernels, and the fronts that need it beside the other fronts
    "baselines.rg_sapf": "escort_env.core.control.expert",
    "baselines.factory": "escort_env.policy",
    "training.residual": "escort_env.fronts.residual",
    "training.gate": "escort_env.fronts.gate",
    "training.safety": "escort_env.fronts.safety",
    "training.single_agent": "escort_env.fronts.single_agent",
    "training.mixture": "escort_env.fronts.mixture",
}


class _Alias(importlib.abc.Loader):
    def __init__(self, new: str) -> None:
        self.new = new

    def create_module(self, spec):
        return importlib.import_module(self.new)

    def exec_module(self, module) -> None:  # the new module is already executed
        pass


class _MovedFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        new = MOVED.get(name)
        if new is None:
            return None
        warnings.warn(
            f"{name} moved to {new}; import it from there (the old name goes in the next release)",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.util.spec_from_loader(name, _Alias(new))


def install() -> None:
    """Put the finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(_MovedFinder())
