"""The paper's hysteresis switch between goal seeking and obstacle avoidance."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

__all__ = ["HysteresisSwitch", "Behaviour"]

Behaviour = Literal["seek", "avoid"]


class HysteresisSwitch:
    """Seek when every range is above `high_m`, avoid when any is below `low_m`, else keep the last.

    A range of None is a sonar that heard no echo: nothing near, it counts as
    far. A NaN range is treated as near (on doubt, avoid).
    """

    def __init__(self, low_m: float = 0.45, high_m: float = 0.55, state: Behaviour = "seek") -> None:
        if not (math.isfinite(low_m) and math.isfinite(high_m) and 0.0 < low_m < high_m):
            raise ValueError(f"need 0 < low_m < high_m, got {low_m}, {high_m}")
        self.low_m = float(low_m)
        self.high_m = float(high_m)
        self.state: Behaviour = "seek"
        self.reset(state)

    def reset(self, state: Behaviour = "seek") -> None:
        if state not in ("seek", "avoid"):
            raise ValueError(f"state must be 'seek' or 'avoid', not {state!r}")
        self.state = state

    def update(self, distances: Sequence[float | None]) -> Behaviour:
        near = [d for d in distances if d is not None]
        if any(math.isnan(d) or d < self.low_m for d in near):
            self.state = "avoid"
        elif all(d > self.high_m for d in near):
            self.state = "seek"
        return self.state
