import numpy as np
import pytest

# imported only by test_readme's subprocesses: it shrinks budgets process-wide (--doctest-modules
# would import it into the test process itself)
collect_ignore = ["readme_budget.py"]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_attitudes(rng, size, max_pitch=1.3):
    """Pitch within ±max_pitch (away from the singularity), yaw anywhere."""
    return rng.uniform(-max_pitch, max_pitch, size), rng.uniform(-np.pi, np.pi, size)
