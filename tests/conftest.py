import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_attitudes(rng, size, max_pitch=1.3):
    """Pitch within ±max_pitch (away from the singularity), yaw anywhere."""
    return rng.uniform(-max_pitch, max_pitch, size), rng.uniform(-np.pi, np.pi, size)
