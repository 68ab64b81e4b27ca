"""The README (and docs/design.md) run as written: every Python block and ``escort-env`` command, in order.

Each block runs in a fresh interpreter in one scratch folder (so a file a block writes or a
YAML block names — a block whose first line is ``# NAME.yaml`` — is there for the next), after
``readme_budget`` has shrunk its budgets (episode length, PPO rollouts, training steps). The
README's text is never edited for the test.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = ("README.md", "docs/design.md")  # the pages whose examples a reader runs
BLOCK = re.compile(r"```(\w*)\n(.*?)```", re.S)


def _blocks(name: str = "README.md") -> list[tuple[str, int, str]]:
    """(language, line, text) of every fenced block of one page."""
    text = (ROOT / name).read_text()
    return [(m.group(1), text[: m.start()].count("\n") + 1, m.group(2)) for m in BLOCK.finditer(text)]


def _commands(text: str) -> list[list[str]]:
    """The ``escort-env`` commands of a shell block (continuations joined, comments dropped)."""
    joined = re.sub(r"\\\n\s*", " ", text)
    out = []
    for line in joined.splitlines():
        words = shlex.split(line, comments=True)
        if words and words[0] == "escort-env":
            out.append(words[1:])
    return out


def _run(args: list[str], cwd: Path, what: str, training: bool) -> None:
    env = {
        "README_BUDGET_TRAINING": "1" if training else "",
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), str(ROOT), os.environ.get("PYTHONPATH", "")]),
        "MPLBACKEND": "Agg",
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
    }
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600, check=False
    )
    print(f"{time.perf_counter() - start:6.1f} s  {what}")  # shown with -s: where the test's time goes
    assert done.returncode == 0, f"{what} failed:\n{done.stdout[-3000:]}\n{done.stderr[-5000:]}"


def test_the_readme_parses_into_blocks_and_commands():
    kinds = [kind for kind, _, _ in _blocks()]
    assert kinds.count("python") >= 6 and sum(len(_commands(t)) for k, _, t in _blocks() if k != "python") >= 8


@pytest.mark.parametrize("name", DOCUMENTS)
def test_every_readme_block_and_command_runs(tmp_path, name):
    ran = 0
    for kind, line, text in _blocks(name):
        first = text.splitlines()[0] if text.strip() else ""
        if kind == "yaml" and (file := re.match(r"#\s*(\S+\.ya?ml)", first)):
            (tmp_path / file.group(1)).write_text(text)
        elif kind == "python":
            script = tmp_path / f"block_{line}.py"
            script.write_text(text)
            prelude = f"import readme_budget; exec(compile(open({str(script)!r}).read(), '{name}:{line}', 'exec'))"
            _run(["-c", prelude], tmp_path, f"{name}:{line} (python)", "stable_baselines3" in text)
            ran += 1
        elif kind in ("bash", "sh", ""):
            for args in _commands(text):
                main = "import readme_budget, sys; from escort_env.tools.cli import main; sys.exit(main(sys.argv[1:]))"
                what = f"{name}:{line}: escort-env {' '.join(args)}"
                _run(["-c", main, *args], tmp_path, what, args[0] in ("train", "evaluate"))
                ran += 1
    assert ran >= (14 if name == "README.md" else 1)
