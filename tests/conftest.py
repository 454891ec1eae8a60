"""Shared test configuration.

Hypothesis runs derandomized so that a test run is reproducible (same examples every time);
the example counts are sized to keep the default run fast on 2 cores.
"""

from hypothesis import HealthCheck, settings

settings.register_profile(
    "cornersim",
    derandomize=True,
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("cornersim")
