"""How hard the fuzz tests try: modest in CI, more under benchmarks/fuzz_long.py (WHEELCHAIR_FUZZ_SCALE)."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

SCALE = max(1, int(os.environ.get("WHEELCHAIR_FUZZ_SCALE", "1")))


def fuzz_settings(examples: int) -> settings:
    """Hypothesis settings for a fuzz test: `examples` in CI, times SCALE in a long run; no deadline."""
    return settings(
        max_examples=examples * SCALE,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture, HealthCheck.data_too_large],
    )
