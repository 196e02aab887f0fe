"""The emulated ultrasonic rangers: nearest echo in the beam cone, specular loss, noise, stuck and dead sensors.

One `SonarArray` holds every sensor of the chair. A ranging of channel i at
the chair's true pose puts the sensor where eq. 5 puts it (body mount rotated
into the world), asks `geometry.cone_echo` for the nearest surface point that
echoes, then adds the scenario's bias and Gaussian noise and may drop the
echo. Each channel draws from its own numpy Generator spawned from the
scenario seed, so a channel's noise does not depend on how often the others
fire: same seed, same ranges.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sim_hw.chair import Pose
from sim_hw.geometry import Echo, Surfaces, cone_echo
from sim_hw.scenario import NoiseSpec, SensorMount, SonarSpec


class SonarArray:
    """The chair's sonars over one world's surfaces; `sensor_stuck` / `sensor_dead` are state to toggle."""

    def __init__(
        self,
        mounts: Sequence[SensorMount],
        surfaces: Surfaces,
        noise: NoiseSpec,
        sonar: SonarSpec,
        seed: int,
    ) -> None:
        self.mounts = tuple(mounts)
        self.surfaces = surfaces
        self.noise = noise
        self.sonar = sonar
        streams = np.random.SeedSequence(seed).spawn(len(self.mounts))
        self._rngs = [np.random.default_rng(stream) for stream in streams]
        self._last: list[float | None] = [None] * len(self.mounts)
        self._fired = [False] * len(self.mounts)
        self.stuck = [False] * len(self.mounts)
        self.dead = [False] * len(self.mounts)
        # Echoes at the pose they were computed for: a chair standing still
        # (idle, arrived, stopped) costs no geometry however often it fires.
        self._cache_pose: Pose | None = None
        self._cache: dict[tuple[int, float], Echo | None] = {}

    def sensor_pose(self, channel: int, pose: Pose) -> Pose:
        """Where sensor `channel` is in the world with the chair at `pose` (eq. 5)."""
        mount = self.mounts[channel]
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        return Pose(
            pose.x + mount.x * c - mount.y * s,
            pose.y + mount.x * s + mount.y * c,
            pose.theta + mount.theta,
        )

    def true_echo(self, channel: int, pose: Pose, max_range_m: float | None = None) -> Echo | None:
        """The noise-free echo of `channel` with the chair at `pose` up to `max_range_m` (default: the mount's)."""
        mount = self.mounts[channel]
        limit = mount.max_range if max_range_m is None else max_range_m
        if pose != self._cache_pose:
            self._cache_pose = pose
            self._cache.clear()
        key = (channel, limit)
        if key in self._cache:
            return self._cache[key]
        x, y, heading = self.sensor_pose(channel, pose)
        echo = cone_echo(
            self.surfaces,
            x,
            y,
            heading,
            mount.half_angle,
            limit,
            self.sonar.specular_angle,
            self.sonar.edge_echoes,
        )
        self._cache[key] = echo
        return echo

    def range(self, channel: int, pose: Pose, max_range_m: float) -> float | None:
        """One ranging of `channel` (metres, None = no echo within the range): what the PIC measures."""
        if not 0 <= channel < len(self.mounts):
            raise IndexError(f"no sonar channel {channel}: the chair has {len(self.mounts)}")
        if self.dead[channel]:
            return None
        if self.stuck[channel] and self._fired[channel]:
            return self._last[channel]
        mount = self.mounts[channel]
        limit = min(mount.max_range, max_range_m)
        rng = self._rngs[channel]
        # Draw both numbers every ranging, echo or not, so a channel's stream
        # advances the same way whatever the world looks like.
        heard = rng.random() >= self.noise.sonar_dropout
        error = self.noise.sonar_bias + self.noise.sonar_sigma * float(rng.standard_normal())
        # Search a little beyond the limit: a far echo plus a negative error is heard.
        reach = limit + max(0.0, -self.noise.sonar_bias) + 4.0 * self.noise.sonar_sigma
        echo = self.true_echo(channel, pose, reach)
        value: float | None = None
        if heard and echo is not None:
            measured = max(echo.range_m + error, self.sonar.min_range)
            value = measured if measured <= limit else None
        self._last[channel] = value
        self._fired[channel] = True
        return value
