"""Shared test configuration.

Hypothesis runs derandomized so that a test run is reproducible (same examples every time);
the example counts are sized to keep the default run fast on 2 cores.
"""

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "cornersim",
    derandomize=True,
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("cornersim")


# --------------------------------------------------------------------------------------------
# CONVENTIONS.md's worked example (the one copy the tests use)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WorkedExample:
    """The worked example of CONVENTIONS.md: an ideal cube corner, apex at the origin.

    The document prints R to 6 decimals, the centroid and distances to 6 (mm), the edge normal
    azimuths to 4 (degrees): compare to half a unit in the last printed place.
    """

    angles_deg: tuple[float, float, float] = (10.0, 20.0, 0.0)  # (phi, theta, gamma)
    l_mm: float = 12.1
    n: float = 1.51
    rotation: tuple = ((0.941511, -0.010313, 0.336824), (-0.010313, 0.998182, 0.059391),
                       (-0.336824, -0.059391, 0.939693))
    centroid_mm: tuple[float, float] = (1.471615, 0.259485)
    #: All six outward normal azimuths, increasing (the opposite three are +180 deg).
    normal_deg: tuple = (28.8817, 89.3724, 151.7444, 208.8817, 269.3724, 331.7444)
    #: Distances from the centroid of the first three edges (by normal azimuth), mm.
    distances_mm: tuple[float, float, float] = (10.597426, 8.051312, 6.165321)
    rotation_atol: float = 5e-7
    mm_atol: float = 5e-7
    deg_atol: float = 5e-5

    @property
    def angles_rad(self) -> np.ndarray:
        """``(phi, theta, gamma)`` in radians."""
        return np.deg2rad(self.angles_deg)


WORKED_EXAMPLE = WorkedExample()


@pytest.fixture(scope="session")
def worked_example() -> WorkedExample:
    """CONVENTIONS.md's worked example (:class:`WorkedExample`)."""
    return WORKED_EXAMPLE
