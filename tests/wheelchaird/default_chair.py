"""The default chair's footprint, track and six rangers (config/chair.toml), for the governor's tests."""

from __future__ import annotations

import math

from wheelchaird.governor import Footprint, SonarMount

FOOTPRINT = Footprint(length=1.1, width=0.65, axle_to_back=0.3)
TRACK = 0.56
# left, front, right, rear (the paper's layout and the rear ranger), front-left, front-right
SONARS = [
    SonarMount(0.75, 0.30, 1.05, 0.26),
    SonarMount(0.80, 0.0, 0.0, 0.26),
    SonarMount(0.75, -0.30, -1.05, 0.26),
    SonarMount(-0.30, 0.0, math.pi, 0.26),
    SonarMount(0.80, 0.25, 0.5, 0.26),
    SonarMount(0.80, -0.25, -0.5, 0.26),
]
