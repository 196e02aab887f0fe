"""The emulated ultrasonic rangers: nearest echo in the beam cone, specular loss, noise, stuck and dead sensors.

One `SonarArray` holds every sensor of the chair. A ranging of channel i at
the chair's true pose puts the sensor where eq. 5 puts it (body mount rotated
into the world), asks `geometry.cone_echo` for the nearest surface point that
echoes, then adds the scenario's bias and Gaussian noise and may drop the
echo. The scenario's `sonar_beam_scale`, `sonar_specular_scale` and
`sonar_sigma_scale` widen or narrow each beam, the specular cut-off and the
noise against what the chair file, the [sonar] table and `sonar_sigma` say
(a world whose sonars are not what the daemon assumes). Each channel draws from its own numpy Generator spawned from the
scenario seed, so a channel's noise does not depend on how often the others
fire: same seed, same ranges.

A ranging draws its noise when it is fired but leaves the cone query until
its value is first asked for (`Ranging.value()`): the PIC keeps only each
channel's latest reading, so a reading overwritten before anyone reads it
costs no geometry. The query is a pure function of the pose the ranging was
fired at, so the value is the same whenever it is computed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sim_hw.chair import Pose
from sim_hw.geometry import Echo, Surfaces, cone_echoes
from sim_hw.scenario import NoiseSpec, SensorMount, SonarSpec


class Ranging:
    """One ranging fired at a pose, its noise drawn; the echo geometry is computed on the first `value()`."""

    __slots__ = ("_sonars", "_channel", "_pose", "_reach", "_limit", "_heard", "_error", "_value", "_done")

    def __init__(
        self,
        sonars: SonarArray | None,
        channel: int,
        pose: Pose | None,
        reach: float,
        limit: float,
        heard: bool,
        error: float,
    ) -> None:
        self._sonars = sonars
        self._channel = channel
        self._pose = pose
        self._reach = reach
        self._limit = limit
        self._heard = heard
        self._error = error
        self._value: float | None = None
        self._done = sonars is None or not heard  # a dropout needs no geometry

    @classmethod
    def known(cls, value: float | None) -> Ranging:
        """A ranging whose value is already known (a dead sensor's None)."""
        ranging = cls(None, -1, None, 0.0, 0.0, False, 0.0)
        ranging._value = value
        return ranging

    def value(self) -> float | None:
        """Metres to the echo, None = no echo within the range."""
        if not self._done:
            sonars = self._sonars
            assert sonars is not None and self._pose is not None
            self._settle(sonars.true_echo(self._channel, self._pose, self._reach))
        return self._value

    def _settle(self, echo: Echo | None) -> None:
        """The value from the noise-free echo: noise added, clamped, cut at the range limit."""
        if echo is not None:
            assert self._sonars is not None
            measured = max(echo.range_m + self._error, self._sonars.sonar.min_range)
            self._value = measured if measured <= self._limit else None
        self._done = True
        self._sonars = None  # the world need not stay reachable from an old reading

    @staticmethod
    def resolve(rangings: Sequence[Ranging]) -> None:
        """Compute the value of every ranging not computed yet, the cone queries of one array's in one
        batch (`geometry.cone_echoes`): the same values as one `value()` each, for about the cost of one."""
        open_ = [r for r in rangings if not r._done]
        by_array: dict[int, list[Ranging]] = {}
        for ranging in open_:
            by_array.setdefault(id(ranging._sonars), []).append(ranging)
        for group in by_array.values():
            sonars = group[0]._sonars
            assert sonars is not None
            echoes = sonars.true_echoes([(r._channel, r._pose, r._reach) for r in group])  # type: ignore[misc]
            for ranging, echo in zip(group, echoes):
                ranging._settle(echo)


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
        self._last: list[Ranging] = [Ranging.known(None)] * len(self.mounts)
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
        return self.true_echoes([(channel, pose, max_range_m)])[0]

    def true_echoes(self, queries: Sequence[tuple[int, Pose, float | None]]) -> list[Echo | None]:
        """`true_echo` of each (channel, pose, max_range_m), the cones not cached computed in one batch."""
        surfaces, noise, sonar = self.surfaces, self.noise, self.sonar
        specular = min(sonar.specular_angle * noise.sonar_specular_scale, math.pi / 2)
        out: list[Echo | None] = [None] * len(queries)
        todo: list[tuple[int, Pose, tuple[int, float]]] = []
        cones: list[tuple[float, float, float, float, float]] = []
        for i, (channel, pose, max_range_m) in enumerate(queries):
            mount = self.mounts[channel]
            limit = mount.max_range if max_range_m is None else max_range_m
            key = (channel, limit)
            if pose == self._cache_pose and key in self._cache:
                out[i] = self._cache[key]
                continue
            x, y, heading = self.sensor_pose(channel, pose)
            todo.append((i, pose, key))
            cones.append((x, y, heading, mount.half_angle * noise.sonar_beam_scale, limit))
        if cones:
            echoes = cone_echoes(surfaces, cones, specular, sonar.edge_echoes)
            for (i, pose, key), echo in zip(todo, echoes):
                out[i] = echo
                if pose != self._cache_pose:
                    self._cache_pose = pose
                    self._cache.clear()
                self._cache[key] = echo
        return out

    def range(self, channel: int, pose: Pose, max_range_m: float) -> float | None:
        """One ranging of `channel` (metres, None = no echo within the range): what the PIC measures."""
        return self.ranging(channel, pose, max_range_m).value()

    def ranging(self, channel: int, pose: Pose, max_range_m: float) -> Ranging:
        """One ranging of `channel` fired now at `pose`: its noise drawn, its value computed when asked."""
        if not 0 <= channel < len(self.mounts):
            raise IndexError(f"no sonar channel {channel}: the chair has {len(self.mounts)}")
        if self.dead[channel]:
            return Ranging.known(None)
        if self.stuck[channel] and self._fired[channel]:
            return self._last[channel]
        mount = self.mounts[channel]
        limit = min(mount.max_range, max_range_m)
        rng = self._rngs[channel]
        noise = self.noise
        # Draw both numbers every ranging, echo or not, so a channel's stream
        # advances the same way whatever the world looks like.
        heard = rng.random() >= noise.sonar_dropout
        sigma = noise.sonar_sigma * noise.sonar_sigma_scale
        error = noise.sonar_bias + sigma * float(rng.standard_normal())
        # Search a little beyond the limit: a far echo plus a negative error is heard.
        reach = limit + max(0.0, -noise.sonar_bias) + 4.0 * sigma
        ranging = Ranging(self, channel, pose, reach, limit, heard, error)
        self._last[channel] = ranging
        self._fired[channel] = True
        return ranging
