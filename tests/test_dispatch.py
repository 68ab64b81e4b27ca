"""The one dispatch mechanism (``core.compiled.dispatch``) and the row splitter (``core.compiled.rows``):
every accelerated function is tested with proof that its kernel ran; the switch; threads."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from escort_env.core import compiled
from escort_env.core.control.adaptive import tracking_input
from escort_env.core.control.formation import target_inside_hull

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")


def test_every_accelerated_function_has_a_test_that_proves_its_kernel_ran():
    """Each ``@accelerated`` function of the core is named in a ``both(...)`` or ``kernels_on(...)``
    of the kernel tests, whose trace fails the test when the kernel did not run."""
    import importlib
    import pkgutil

    import escort_env.core

    for info in pkgutil.walk_packages(escort_env.core.__path__, "escort_env.core."):
        importlib.import_module(info.name)
    here = Path(__file__).parent
    text = "".join((here / name).read_text() for name in ("test_compiled.py", "test_compiled_step.py"))
    untested = []
    for name, fn in compiled.REGISTRY.items():
        short = fn.__qualname__  # "Class.method" or "function"
        proofs = (f"both({short}", f"ran=[{short}", f", {short}]", f", {short},", f"kernels_on({short}")
        if not any(p in text for p in proofs) and not re.search(rf"both\(\w+\.{short.split('.')[-1]}\b", text):
            untested.append(name)
    assert not untested, f"accelerated functions without a kernel test that proves the kernel ran: {untested}"


def test_switch_restores_state():
    before = compiled.enabled()
    with compiled.disabled():
        assert not compiled.enabled()
    assert compiled.enabled() == before


def test_threads_split_rows_without_changing_results(monkeypatch):
    from escort_env.core.compiled import rows

    rng = np.random.default_rng(7)
    N = 3 * rows.PARALLEL_ROWS + 1
    escorts = rng.normal(size=(N, 8, 3))
    target = rng.normal(size=(N, 3)) * 0.5
    args = dict(
        pitch=rng.uniform(-1.3, 1.3, (N, 8)),
        yaw=rng.uniform(-4, 4, (N, 8)),
        body_velocity=rng.normal(size=(N, 8, 3)),
        hand_velocity=rng.normal(size=(N, 8, 3)),
        hand_length=np.ones((N, 8)),
        v_ref=rng.normal(size=(N, 8, 3)),
        v_ref_dot=rng.normal(size=(N, 8, 3)),
        phi_hat=rng.normal(size=(N, 8, 12)),
        k_a=30.0,
    )
    results = []
    monkeypatch.setattr(rows, "LIGHT_PARALLEL_ROWS", rows.PARALLEL_ROWS)  # split the light kernels too
    for threads in (1, 3):
        monkeypatch.setattr(rows, "THREADS", threads)
        results.append((target_inside_hull(escorts, target), *tracking_input(**args)))
    for one, split in zip(*results):
        np.testing.assert_array_equal(split, one)
    assert results[0][0].any() and not results[0][0].all()
