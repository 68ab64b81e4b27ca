"""The layout's rules (README "Architecture"): imports run one way, no circle, small modules."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("escort_env", "baselines", "training")
MAX_LINES = 500


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _imports(name: str, path: Path) -> set[str]:
    """Every project module ``name`` imports, at any depth of its code (function-level too),
    including the modules named by ``importlib.import_module("...")`` with a literal."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "import_module" and node.args:
            if isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                targets = [node.args[0].value]
        found.update(t for t in targets if t in MODULES and t != name)
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _is_package_of(pkg: str, module: str) -> bool:
    return module == pkg or module.startswith(pkg + ".")


def test_no_import_circle():
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    cycles: list[list[str]] = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(GRAPH[node]):
            if state.get(nxt) == 1:
                cycles.append(path[path.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for name in sorted(GRAPH):
        if name not in state:
            visit(name, [name])
    assert not cycles, "import circles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_the_core_imports_nothing_else_of_the_project():
    bad = {
        m: sorted(t for t in targets if not _is_package_of("escort_env.core", t))
        for m, targets in GRAPH.items()
        if _is_package_of("escort_env.core", m)
    }
    assert not {m: t for m, t in bad.items() if t}


def test_nothing_above_the_core_calls_a_kernel():
    # the choice between a kernel and its numpy reference is made in the core (compiled.dispatch)
    bad = {
        m: sorted(t for t in targets if _is_package_of("escort_env.core.compiled", t))
        for m, targets in GRAPH.items()
        if not _is_package_of("escort_env.core", m)
    }
    assert not {m: t for m, t in bad.items() if t}


#: The layers from the bottom up; a module may import its own layer and those below it. The
#: data modules (config, scenarios) and the policy interface sit just above the core.
LAYERS = (
    ("escort_env.core",),
    (
        "escort_env.config",
        "escort_env.data_files",
        "escort_env.tuned",
        "escort_env.scenarios",
        "escort_env.policy",
        "escort_env.extras",
        "escort_env._moved",
    ),
    ("escort_env.world",),
    ("escort_env.task",),
    ("escort_env.fronts", "escort_env.escort_v0"),
    ("escort_env.tools", "escort_env"),
)


def _layer(module: str) -> int | None:
    best = None
    for k, names in enumerate(LAYERS):
        for name in names:
            if _is_package_of(name, module) and (best is None or len(name) > len(best[1])):
                best = (k, name)
    return None if best is None else best[0]


def test_each_layer_imports_only_itself_and_the_layers_below():
    bad = {}
    for m, targets in GRAPH.items():
        if not _is_package_of("escort_env", m) or m == "escort_env":
            continue
        up = sorted(t for t in targets if _is_package_of("escort_env", t) and (_layer(t) or 0) > _layer(m))
        if up:
            bad[m] = up
    assert not bad, f"imports upwards: {bad}"


def test_the_layers_are_folders():
    for folder in (
        "core/physics",
        "core/control",
        "core/guidance",
        "core/sensing",
        "core/rules",
        "task",
        "fronts",
        "tools",
    ):
        assert (ROOT / "escort_env" / folder / "__init__.py").is_file(), folder
    flat = sorted(p.name for p in (ROOT / "escort_env" / "core").glob("*.py"))
    assert flat == ["__init__.py", "acceleration.py", "renamed.py", "validation.py"], flat


def test_the_package_never_imports_baselines_or_training_except_the_cli():
    bad = {
        m: sorted(t for t in targets if t.split(".")[0] in ("baselines", "training"))
        for m, targets in GRAPH.items()
        if _is_package_of("escort_env", m) and m != "escort_env.tools.cli"
    }
    assert not {m: t for m, t in bad.items() if t}


def test_baselines_stand_on_the_core_config_and_policy_only():
    allowed = ("escort_env.core", "escort_env.config", "escort_env.policy", "baselines")
    bad = {
        m: sorted(t for t in targets if not any(_is_package_of(a, t) for a in allowed))
        for m, targets in GRAPH.items()
        if _is_package_of("baselines", m)
    }
    assert not {m: t for m, t in bad.items() if t}


@pytest.mark.parametrize("folder", [*PACKAGES, "tests", "benchmarks"])
def test_no_module_over_500_lines(folder):
    long = {
        str(p.relative_to(ROOT)): n
        for p in (ROOT / folder).rglob("*.py")
        if (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_the_rules_see_the_imports_they_check():
    # guards the checker itself: a known one-way edge and a known lazy import are found
    assert "escort_env.world" in GRAPH["escort_env.task.escort_task"]
    assert "training.train" in GRAPH["escort_env.tools.cli"]
    assert "escort_env.policy" in GRAPH["escort_env.tools.cli"]  # a function-level relative import
