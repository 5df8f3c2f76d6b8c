"""The Hypothesis budget every fuzz test shares: bounded and derandomised in CI, longer under
``make fuzz`` (``FLIGHTSW_FUZZ_EXAMPLES``)."""

import os

from hypothesis import HealthCheck, settings

EXAMPLES = int(os.environ.get("FLIGHTSW_FUZZ_EXAMPLES", "300"))
FUZZ = settings(
    max_examples=EXAMPLES, derandomize=EXAMPLES <= 1000, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)  # fmt: skip
