"""The hysteresis switch: 0.45 m in, 0.55 m out, keep the last in between."""

from __future__ import annotations

import math

import pytest

from wheelchaird.switch import HysteresisSwitch


def test_switches_with_hysteresis() -> None:
    sw = HysteresisSwitch(0.45, 0.55)
    assert sw.state == "seek"
    assert sw.update([1.0, 2.0, None]) == "seek"
    assert sw.update([1.0, 0.50, None]) == "seek"  # in the band: keep
    assert sw.update([1.0, 0.44, None]) == "avoid"
    assert sw.update([1.0, 0.50, None]) == "avoid"  # in the band: keep
    assert sw.update([0.55, 0.56, None]) == "avoid"  # 0.55 is not above 0.55
    assert sw.update([0.56, 0.56, None]) == "seek"


def test_no_echo_is_far_and_nan_is_near() -> None:
    sw = HysteresisSwitch()
    assert sw.update([None, None, None]) == "seek"
    assert sw.update([None, math.nan, None]) == "avoid"


def test_thresholds_from_config_and_reset() -> None:
    sw = HysteresisSwitch(low_m=1.0, high_m=1.2)
    assert sw.update([0.9]) == "avoid"
    sw.reset()
    assert sw.state == "seek"
    sw.reset("avoid")
    assert sw.update([1.1]) == "avoid"
    with pytest.raises(ValueError):
        HysteresisSwitch(0.6, 0.5)
    with pytest.raises(ValueError):
        sw.reset("fast")  # type: ignore[arg-type]
