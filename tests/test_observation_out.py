"""``observe(out=...)``: the observations written into a caller's wider rows (a residual window's
slot), on the numpy reference and the compiled kernel alike, and a wrong ``out`` refused."""

from __future__ import annotations

import numpy as np
import pytest

from escort_env.core import compiled
from escort_env.core.control.rigidity import minimally_rigid_edges
from escort_env.core.physics.obstacles import Obstacle, ObstacleField
from escort_env.core.rules.observation import ObservationLayout, neighbour_table, observe
from escort_env.core.sensing.messages import MESSAGE_SIZE, Received
from tests.test_compiled import observe_arguments


def _arguments(rng, B: int = 16, n: int = 9, num_obstacles: int = 4):
    obstacles = [
        [Obstacle(kind="sphere", center=tuple(rng.uniform(-20, 20, 3)), radius=2.0) for _ in range(int(k))]
        for k in rng.integers(0, 4, B)  # fewer than the layout's slots: padded rows too
    ]
    edges = minimally_rigid_edges(rng.normal(size=(n, 3)))
    layout = ObservationLayout(max_degree=neighbour_table(edges, n)[0].shape[1], num_obstacles=num_obstacles)
    received = Received(
        held=rng.normal(size=(B, n, n, MESSAGE_SIZE)),
        arrived=rng.uniform(size=(B, n, n)) < 0.5,
        ever=rng.uniform(size=(B, n, n)) < 0.8,
        age=np.zeros((B, n, n)),
    )
    args = observe_arguments(rng, edges, ObstacleField.build(obstacles, B), layout, 40.0)
    return (*args, received), layout


@pytest.mark.parametrize("kernels", [False, True])
def test_observations_fill_the_first_columns_of_wider_rows(kernels):
    if kernels and not compiled.available():
        pytest.skip("numba is not installed")
    args, layout = _arguments(np.random.default_rng(3))
    before = compiled.enabled()
    compiled.set_enabled(kernels)
    try:
        expected = observe(*args)
        wide = np.full(expected.shape[:2] + (layout.size + 4,), 7.0, dtype=np.float32)
        assert observe(*args, out=wide) is wide
    finally:
        compiled.set_enabled(before)
    assert expected.shape[-1] == layout.size
    np.testing.assert_array_equal(wide[..., : layout.size], expected)
    assert (wide[..., layout.size :] == 7.0).all()  # the caller's columns are left alone


def test_a_wrong_out_is_refused():
    args, layout = _arguments(np.random.default_rng(4))
    B, A = args[4].shape[0], len(args[0])
    for bad in (
        np.zeros((B, A, layout.size - 1), dtype=np.float32),  # too narrow
        np.zeros((B, A, layout.size), dtype=np.float64),  # not float32
        np.zeros((B, A, 2 * layout.size), dtype=np.float32)[..., ::2],  # not contiguous
        np.zeros((B + 1, A, layout.size), dtype=np.float32),  # another batch
    ):
        with pytest.raises(ValueError, match="C-contiguous float32"):
            observe(*args, out=bad)
