"""The paper's EKF (eq. 7-18): encoder-driven prediction, gated sequential sonar updates against map planes.

State x = [x, y, theta] (world frame), control u = [Vg, Vd] = (left, right)
wheel speeds measured by the encoders. docs/navigation.md derives every
Jacobian and explains the choices the paper leaves open: data association
(which wall a sonar sees), the gate, the ambiguity and glancing rules, and
why the encoder pose rows z1..z3 are off by default.

The 3x3 arithmetic is written out in plain floats: with matrices this small,
numpy's per-call overhead costs more than the arithmetic (benchmarks/bench_core.py).
Only the data association, vectorised over sensors x map segments, uses numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from wheelchaird.chairconfig import ChairConfig
from wheelchaird.mapfile import MapModel
from wheelchaird.localisation.odometry import Integration, wrap_angle

__all__ = [
    "Ekf",
    "EkfParams",
    "Outcome",
    "UpdateReport",
    "chi2_1dof",
    "motion_model",
    "range_model",
    "plane_of_segment",
]

Outcome = Literal["used", "gate", "far", "ambiguous", "glancing", "endpoint", "no_surface", "no_echo", "invalid"]


# Added to the range of a segment a sensor cannot see: any real range is far below.
_HIDDEN = 1e9


def chi2_1dof(probability: float) -> float:
    """Quantile of the chi-square distribution with one degree of freedom."""
    z = NormalDist().inv_cdf(0.5 + probability / 2.0)
    return z * z


class EkfParams(BaseModel):
    """EKF tuning: the paper's ΔVg, ΔVd, P0 = diag(εx, εy, εθ), σd; and the choices it leaves open."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    dv_left_m_s: float = Field(0.015, gt=0.0, description="ΔVg: bound of the uniform left-wheel speed error, m/s")
    dv_right_m_s: float = Field(0.015, gt=0.0, description="ΔVd: bound of the uniform right-wheel speed error, m/s")
    p0: tuple[float, float, float] = Field(
        (0.01, 0.01, 0.003), description="P0 diagonal (εx, εy, εθ): variances, m², m², rad²"
    )
    sigma_range_m: float | list[float] = Field(0.03, description="σd: one for all sonars, or one per sensor, m")
    gate_probability: float = Field(0.99, gt=0.0, lt=1.0, description="χ² 1-dof gate on each sonar row")
    use_encoder_pose_rows: bool = Field(False, description="apply the paper's z1..z3 (double counts: see docs)")
    sigma_encoder_pose: tuple[float, float, float] = Field((0.05, 0.05, 0.02), description="σx, σy, σθ of z1..z3")
    ambiguity_margin_m: float = Field(
        0.15, ge=0.0, description="skip a reading when a second surface is expected within this of the first"
    )
    edge_margin_m: float = Field(
        0.05, ge=0.0, description="the modelled echo point must lie this far inside the segment's ends"
    )
    max_incidence_rad: float = Field(
        0.45, ge=0.0, lt=math.pi / 2, description="skip a wall whose echo ray meets it more obliquely (glancing)"
    )
    max_used_range_m: float = Field(
        2.9, gt=0.0, description="use no sonar reading farther than this, m: the widest, weakest echoes"
    )
    integration: Integration = "midpoint"
    min_variance: float = Field(1e-10, gt=0.0, description="floor of P's eigenvalues when it is repaired")

    @field_validator("p0", "sigma_encoder_pose")
    @classmethod
    def _positive(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(math.isfinite(a) and a > 0 for a in v):
            raise ValueError("every entry must be positive and finite")
        return v

    @field_validator("sigma_range_m")
    @classmethod
    def _sigma(cls, v: float | list[float]) -> float | list[float]:
        vals = v if isinstance(v, list) else [v]
        if not vals or not all(math.isfinite(a) and a > 0 for a in vals):
            raise ValueError("every σ must be positive and finite")
        return v


# -- models (pure functions, tested against finite differences) -------------


def motion_model(
    state: Sequence[float], v_left: float, v_right: float, dt: float, track_m: float, integration: Integration = "midpoint"
) -> tuple[tuple[float, float, float], tuple[float, float], tuple[tuple[float, float], ...]]:
    """Eq. 1 and its Jacobians: (x', (A02, A12), G) with A = I + A02 e0 e2ᵀ + A12 e1 e2ᵀ.

    G = ∂x'/∂(Vg, Vd), rows x, y, θ; columns left, right (the paper's B = G).
    """
    x, y, th = state
    v = 0.5 * (v_left + v_right)
    dth = dt * (v_right - v_left) / track_m
    if integration == "midpoint":
        thm = th + 0.5 * dth
        k = 0.5 * dt / track_m  # ∂θm/∂Vd = +k, ∂θm/∂Vg = -k
    else:
        thm = th
        k = 0.0
    c, s = math.cos(thm), math.sin(thm)
    vdt = v * dt
    nxt = (x + vdt * c, y + vdt * s, wrap_angle(th + dth))
    a02, a12 = -vdt * s, vdt * c
    hdt = 0.5 * dt
    g = (
        (hdt * c + vdt * s * k, hdt * c - vdt * s * k),
        (hdt * s - vdt * c * k, hdt * s + vdt * c * k),
        (-dt / track_m, dt / track_m),
    )
    return nxt, (a02, a12), g


def plane_of_segment(x1: float, y1: float, x2: float, y2: float) -> tuple[float, float]:
    """Normal form (Pn, Pr) of the segment's line: p·(cos Pn, sin Pn) = Pr with Pr >= 0."""
    dx, dy = x2 - x1, y2 - y1
    pn = math.atan2(dx, -dy)  # normal (-dy, dx) rotated to the angle of (cos, sin)
    pr = x1 * math.cos(pn) + y1 * math.sin(pn)
    if pr < 0.0:
        pn, pr = wrap_angle(pn + math.pi), -pr
    return pn, pr


def range_model(
    state: Sequence[float],
    mount: tuple[float, float, float],
    plane: tuple[float, float, float],
    half_angle: float | None = None,
) -> tuple[float, tuple[float, float, float]]:
    """Predicted sonar range to a plane and its Jacobian row H (eq. 5, 6 and 17).

    mount = (x_b, y_b, θc) in the body frame (x forward, y left); plane =
    (Pn, Pr, Pv). The perpendicular distance D is eq. 6; in body form
    ∂D/∂θ = Pv (x_b sin(θ-Pn) + y_b cos(θ-Pn)), which is the paper's
    -Pv (xci cos(θ-Pn) - yci sin(θ-Pn)) with xci = -y_b, yci = x_b.

    With `half_angle` given, a wall whose normal lies outside the beam (the
    angle α between the beam axis and the direction to the wall's foot exceeds
    the half-angle) echoes first where the cone's edge ray meets it:
    range D / cos β with β = |α| - half_angle, the incidence of that ray.
    The model is continuous with a continuous gradient at β = 0.
    """
    x, y, th = state
    xb, yb, tc = mount
    pn, pr, pv = plane
    c, s = math.cos(th), math.sin(th)
    xi = x + xb * c - yb * s
    yi = y + xb * s + yb * c
    cn, sn = math.cos(pn), math.sin(pn)
    d = pv * (pr - xi * cn - yi * sn)
    a = th - pn
    h0, h1, h2 = -pv * cn, -pv * sn, pv * (xb * math.sin(a) + yb * math.cos(a))
    if half_angle is None:
        return d, (h0, h1, h2)
    alpha = wrap_angle((pn if pv > 0 else pn + math.pi) - th - tc)
    beta = abs(alpha) - half_angle
    if beta <= 0.0:
        return d, (h0, h1, h2)
    cb = math.cos(beta)
    tb = math.tan(beta)
    sign = 1.0 if alpha > 0 else -1.0
    return d / cb, (h0 / cb, h1 / cb, (h2 - d * tb * sign) / cb)


def beam_incidence(
    state: Sequence[float], mount: tuple[float, float, float], plane: tuple[float, float, float], half_angle: float
) -> tuple[float, float]:
    """(α, β): angle from the beam axis to the wall's normal direction, and the incidence of the echo ray."""
    pn, _, pv = plane
    alpha = wrap_angle((pn if pv > 0 else pn + math.pi) - state[2] - mount[2])
    return alpha, max(0.0, abs(alpha) - half_angle)


# -- the filter ---------------------------------------------------------------


@dataclass(frozen=True)
class UpdateReport:
    """What happened to each sensor's reading this cycle (sensor order of the chair file)."""

    outcomes: tuple[Outcome, ...]
    nis: tuple[float | None, ...]
    expected_m: tuple[float | None, ...]
    segment: tuple[int | None, ...]

    def _where(self, what: str) -> list[int]:
        return [i for i, o in enumerate(self.outcomes) if o == what]

    @property
    def used(self) -> list[int]:
        return self._where("used")

    @property
    def rejected_gate(self) -> list[int]:
        return self._where("gate")

    @property
    def ambiguous(self) -> list[int]:
        return self._where("ambiguous")


class Ekf:
    """Pose estimate from encoder speeds (predict) and sonar ranges against a map (update)."""

    def __init__(self, params: EkfParams, chair: ChairConfig, planes: MapModel | np.ndarray) -> None:
        self.params = params
        self.track_m = chair.drive.track_m
        seg = planes.segments() if isinstance(planes, MapModel) else np.asarray(planes, dtype=float).reshape(-1, 4)
        self._seg = seg
        self._mounts = [(s.x, s.y, s.theta) for s in chair.sensors]
        self._half_list = [s.half_angle for s in chair.sensors]
        self._half = np.array([[s.half_angle] for s in chair.sensors])
        self._tan_half = np.tan(self._half)
        self._max_range = np.array([[s.max_range] for s in chair.sensors])
        n = len(chair.sensors)
        sig = params.sigma_range_m
        if isinstance(sig, list):
            if len(sig) != n:
                raise ValueError(f"sigma_range_m has {len(sig)} entries for {n} sensors")
            self._r = [float(s) ** 2 for s in sig]
        else:
            self._r = [float(sig) ** 2] * n
        self._gate = chi2_1dof(params.gate_probability)
        self._gate_sigma = math.sqrt(self._gate)
        q = 1.0 / 3.0
        self._q = (params.dv_left_m_s**2 * q, params.dv_right_m_s**2 * q)
        # Segment geometry for the association, and one plane per infinite line.
        self._planes: list[tuple[float, float]] = [plane_of_segment(*map(float, row)) for row in seg]
        ids: list[int] = []
        for k, (pn, pr) in enumerate(self._planes):
            for j in range(k):
                pn2, pr2 = self._planes[j]
                if abs(pr - pr2) < 1e-6 and abs(wrap_angle(pn - pn2)) < 1e-6:
                    ids.append(ids[j])
                    break
            else:
                ids.append(k)
        self._plane_id = np.array(ids, dtype=int)
        self._seg_len = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) if len(seg) else np.zeros(0)
        self._seg_list = [tuple(float(v) for v in row) for row in seg]
        self._seg_len_list = [float(v) for v in self._seg_len]
        self._plane_id_row = self._plane_id[None, :]
        shape = (len(self._mounts), len(seg))
        self._zeros = np.zeros(shape)
        self._ones = np.ones(shape)
        self._eps = np.full(shape, 1e-300)
        self._false = np.zeros(shape, dtype=bool)
        self._k_full = np.broadcast_to(self._tan_half, shape).copy()
        self._max_range_full = np.broadcast_to(self._max_range, shape).copy()
        self._hidden_full = np.full(shape, _HIDDEN)
        self._p0_c = (seg[:, 0] + 1j * seg[:, 1])[None, :]
        self._p1_c = (seg[:, 2] + 1j * seg[:, 3])[None, :]
        self._inv_len2 = 1.0 / np.maximum(self._seg_len, 1e-12) ** 2
        self._mount_c = np.array([[complex(m[0], m[1])] for m in self._mounts])
        self._unrot_c = np.array([[complex(math.cos(m[2]), -math.sin(m[2]))] for m in self._mounts])
        self._x = (0.0, 0.0, 0.0)
        self._p = self._diag(params.p0)

    # -- state ----------------------------------------------------------------
    @staticmethod
    def _diag(d: Sequence[float]) -> list[float]:
        # symmetric 3x3 stored as p00, p01, p02, p11, p12, p22
        return [float(d[0]), 0.0, 0.0, float(d[1]), 0.0, float(d[2])]

    @property
    def pose(self) -> np.ndarray:
        return np.array(self._x)

    @property
    def cov(self) -> np.ndarray:
        p00, p01, p02, p11, p12, p22 = self._p
        return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])

    def reset(self, pose: Sequence[float], P0: np.ndarray | Sequence[Sequence[float]] | None = None) -> None:
        """Start from `pose` with covariance P0 (default: the params' diagonal)."""
        x, y, th = (float(v) for v in pose)
        if not all(math.isfinite(v) for v in (x, y, th)):
            raise ValueError(f"pose {tuple(pose)} is not finite")
        self._x = (x, y, wrap_angle(th))
        if P0 is None:
            self._p = self._diag(self.params.p0)
        else:
            m = np.asarray(P0, dtype=float)
            if m.shape != (3, 3) or not np.all(np.isfinite(m)):
                raise ValueError("P0 must be a finite 3x3 matrix")
            m = 0.5 * (m + m.T)
            if np.linalg.eigvalsh(m).min() <= 0.0:
                raise ValueError("P0 must be positive definite")
            self._p = [m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2]]
            self._p = [float(v) for v in self._p]

    # -- prediction (eq. 7-12) -----------------------------------------------
    def predict(self, v_left: float, v_right: float, dt: float) -> None:
        """x = f(x, u) (eq. 1); P = A P Aᵀ + G Qmax Gᵀ with Qmax = diag(ΔVg²/3, ΔVd²/3)."""
        if not (math.isfinite(v_left) and math.isfinite(v_right) and math.isfinite(dt)) or dt < 0.0:
            raise ValueError(f"predict needs finite speeds and dt >= 0, got ({v_left}, {v_right}, {dt})")
        self._x, (a, b), g = motion_model(self._x, v_left, v_right, dt, self.track_m, self.params.integration)
        p00, p01, p02, p11, p12, p22 = self._p
        q0, q1 = self._q
        (g00, g01), (g10, g11), (g20, g21) = g
        self._p = [
            p00 + 2 * a * p02 + a * a * p22 + g00 * g00 * q0 + g01 * g01 * q1,
            p01 + a * p12 + b * p02 + a * b * p22 + g00 * g10 * q0 + g01 * g11 * q1,
            p02 + a * p22 + g00 * g20 * q0 + g01 * g21 * q1,
            p11 + 2 * b * p12 + b * b * p22 + g10 * g10 * q0 + g11 * g11 * q1,
            p12 + b * p22 + g10 * g20 * q0 + g11 * g21 * q1,
            p22 + g20 * g20 * q0 + g21 * g21 * q1,
        ]
        self._keep_spd()

    # -- update (eq. 13-18) ---------------------------------------------------
    def _scalar_update(self, h: tuple[float, float, float], nu: float, r: float, gate: bool) -> tuple[bool, float]:
        """One scalar row: gate on NIS, gain, Joseph-form covariance. Returns (applied, nis)."""
        p00, p01, p02, p11, p12, p22 = self._p
        h0, h1, h2 = h
        u0 = p00 * h0 + p01 * h1 + p02 * h2
        u1 = p01 * h0 + p11 * h1 + p12 * h2
        u2 = p02 * h0 + p12 * h1 + p22 * h2
        s = h0 * u0 + h1 * u1 + h2 * u2 + r
        if not s > 0.0:
            return False, math.inf
        nis = nu * nu / s
        if gate and nis > self._gate:
            return False, nis
        w0, w1, w2 = u0 / s, u1 / s, u2 / s
        x, y, th = self._x
        self._x = (x + w0 * nu, y + w1 * nu, wrap_angle(th + w2 * nu))
        # Joseph form: P = K P Kᵀ + W r Wᵀ with K = I - W H.
        k00, k01, k02 = 1.0 - w0 * h0, -w0 * h1, -w0 * h2
        k10, k11, k12 = -w1 * h0, 1.0 - w1 * h1, -w1 * h2
        k20, k21, k22 = -w2 * h0, -w2 * h1, 1.0 - w2 * h2
        # M = K P (full 3x3)
        m00 = k00 * p00 + k01 * p01 + k02 * p02
        m01 = k00 * p01 + k01 * p11 + k02 * p12
        m02 = k00 * p02 + k01 * p12 + k02 * p22
        m10 = k10 * p00 + k11 * p01 + k12 * p02
        m11 = k10 * p01 + k11 * p11 + k12 * p12
        m12 = k10 * p02 + k11 * p12 + k12 * p22
        m20 = k20 * p00 + k21 * p01 + k22 * p02
        m21 = k20 * p01 + k21 * p11 + k22 * p12
        m22 = k20 * p02 + k21 * p12 + k22 * p22
        self._p = [
            m00 * k00 + m01 * k01 + m02 * k02 + w0 * w0 * r,
            0.5 * (m00 * k10 + m01 * k11 + m02 * k12 + m10 * k00 + m11 * k01 + m12 * k02) + w0 * w1 * r,
            0.5 * (m00 * k20 + m01 * k21 + m02 * k22 + m20 * k00 + m21 * k01 + m22 * k02) + w0 * w2 * r,
            m10 * k10 + m11 * k11 + m12 * k12 + w1 * w1 * r,
            0.5 * (m10 * k20 + m11 * k21 + m12 * k22 + m20 * k10 + m21 * k11 + m22 * k12) + w1 * w2 * r,
            m20 * k20 + m21 * k21 + m22 * k22 + w2 * w2 * r,
        ]
        self._keep_spd()
        return True, nis

    def _innovation_variance(self, h: tuple[float, float, float], r: float) -> float:
        p00, p01, p02, p11, p12, p22 = self._p
        h0, h1, h2 = h
        return (
            h0 * (p00 * h0 + p01 * h1 + p02 * h2)
            + h1 * (p01 * h0 + p11 * h1 + p12 * h2)
            + h2 * (p02 * h0 + p12 * h1 + p22 * h2)
            + r
        )

    def update_pose(self, z_pose: Sequence[float]) -> list[bool]:
        """The paper's encoder rows z1..z3 (h = identity), gated; see docs for why they are off by default."""
        sx, sy, st = self.params.sigma_encoder_pose
        applied = []
        for i, (z, sigma) in enumerate(zip(z_pose, (sx, sy, st))):
            if not math.isfinite(z):
                applied.append(False)
                continue
            nu = z - self._x[i]
            if i == 2:
                nu = wrap_angle(nu)
            h = (1.0 if i == 0 else 0.0, 1.0 if i == 1 else 0.0, 1.0 if i == 2 else 0.0)
            applied.append(self._scalar_update(h, nu, sigma * sigma, gate=True)[0])
        return applied

    def associate(self) -> list[tuple[Outcome, int | None, tuple[float, float, float] | None, float | None]]:
        """For each sensor at the current pose: (status, segment, plane (Pn, Pr, Pv), expected range).

        The surface a sonar hears is the nearest map point inside its beam cone
        and range (computed for every segment at once). That reading is
        modelled by the segment's plane (`range_model`: eq. 6, or the cone-edge
        echo) only when the modelled echo point is that nearest point and lies
        on the segment away from its ends ("endpoint" otherwise: a corner or a
        door jamb), the echo ray meets the wall at most `max_incidence_rad`
        from its normal ("glancing" otherwise: it may reflect away), and no
        surface on another line is expected within `ambiguity_margin_m` plus
        the gate's width (sqrt of the χ² threshold times the row's predicted
        standard deviation) of it ("ambiguous").
        """
        n_s = len(self._mounts)
        seg = self._seg
        if len(seg) == 0:
            return [("no_surface", None, None, None)] * n_s
        x, y, th = self._x
        # Complex arithmetic keeps the numpy call count (its cost here) low:
        # sensor positions S = X + m_b e^{iθ}; segment ends in each sensor's
        # frame e = (P - S) e^{-i(θ+θc)}, u = Re e along the beam, w = Im e to the left.
        rot = complex(math.cos(th), math.sin(th))
        sens = complex(x, y) + self._mount_c * rot  # (S, 1)
        back = self._unrot_c * rot.conjugate()  # (S, 1)
        e0 = (self._p0_c - sens) * back  # (S, N)
        e1 = (self._p1_c - sens) * back
        u0, w0, u1, w1 = e0.real, e0.imag, e1.real, e1.imag
        # The part t in [lo, hi] of each segment inside the cone |w| <= k u,
        # from the two edge constraints g(t) = g0 + t (g1 - g0) >= 0: a
        # constraint whose sign changes along the segment cuts it at
        # t* = g0 / (g0 - g1). Written with max(±g, 0) so that no branch,
        # mask or warning is needed, and every operand already has the full
        # (sensors, segments) shape: at this size numpy's cost is per call,
        # doubled for scalar or mixed-type operands.
        zero, eps = self._zeros, self._eps
        ku0, ku1 = self._k_full * u0, self._k_full * u1
        lo = zero
        hi = self._ones
        hidden = self._false
        for g0, g1 in ((ku0 - w0, ku1 - w1), (ku0 + w0, ku1 + w1)):
            n0, p0 = np.maximum(-g0, zero), np.maximum(g0, zero)
            n1, p1 = np.maximum(-g1, zero), np.maximum(g1, zero)
            lo = np.maximum(lo, n0 / (n0 + p1 + eps))  # g0 < 0 <= g1: enters the cone at t*
            hi = np.minimum(hi, self._ones - n1 / (n1 + p0 + eps))  # g0 >= 0 > g1: leaves at t*
            hidden = hidden | ((p0 + p1) == zero)  # both ends outside this edge
        d = e1 - e0
        tf = -(u0 * d.real + w0 * d.imag) * self._inv_len2
        dist = np.abs(e0 + np.minimum(np.maximum(tf, lo), hi) * d)
        hidden = hidden | (lo > hi) | (dist > self._max_range_full)
        dist = dist + hidden * self._hidden_full
        # Nearest surface of each sensor, and the nearest one on any other line.
        near = dist.argmin(axis=1)
        same_line = self._plane_id_row == self._plane_id[near][:, None]
        r2_l = (dist + same_line * self._hidden_full).min(axis=1).tolist()
        near_l = near.tolist()
        dist_l = dist.tolist()
        r1_l = [row[j] for row, j in zip(dist_l, near_l)]
        xi = [[v.real] for v in sens[:, 0].tolist()]
        yi = [[v.imag] for v in sens[:, 0].tolist()]
        hd = [[th + m[2]] for m in self._mounts]
        out: list[tuple[Outcome, int | None, tuple[float, float, float] | None, float | None]] = []
        margin = self.params.edge_margin_m
        for i in range(n_s):
            j, r1 = near_l[i], r1_l[i]
            if r1 >= _HIDDEN:
                out.append(("no_surface", None, None, None))
                continue
            pn, pr = self._planes[j]
            sx, sy = xi[i][0], yi[i][0]
            side = pr - sx * math.cos(pn) - sy * math.sin(pn)
            if abs(side) < 1e-9:
                out.append(("glancing", j, None, r1))
                continue
            plane = (pn, pr, 1.0 if side > 0 else -1.0)
            alpha, beta = beam_incidence(self._x, self._mounts[i], plane, self._half_list[i])
            if beta > self.params.max_incidence_rad:
                out.append(("glancing", j, None, r1))
                continue
            # The echo point the plane model predicts: the foot, or the edge ray's hit.
            model, h = range_model(self._x, self._mounts[i], plane, self._half_list[i])
            ray = hd[i][0] + (0.0 if beta == 0.0 else math.copysign(self._half_list[i], alpha))
            if beta == 0.0:
                ray = pn if side > 0 else pn + math.pi
            px, py = sx + model * math.cos(ray), sy + model * math.sin(ray)
            x1, y1, x2, y2 = self._seg_list[j]
            length = self._seg_len_list[j]
            tp = ((px - x1) * (x2 - x1) + (py - y1) * (y2 - y1)) / (length * length)
            if abs(model - r1) > 1e-6 or tp * length < margin or (1.0 - tp) * length < margin:
                out.append(("endpoint", j, None, r1))
                continue
            # Ambiguous when another line's surface is within the margin plus the
            # gate's width of this row's predicted spread: the pose's own
            # uncertainty could make either the nearest.
            if r2_l[i] - r1 < self.params.ambiguity_margin_m + self._gate_sigma * math.sqrt(
                self._innovation_variance(h, self._r[i])
            ):
                out.append(("ambiguous", j, None, r1))
                continue
            out.append(("used", j, plane, r1))
        return out

    def update_ranges(
        self, ranges_m: Sequence[float | None], encoder_pose: Sequence[float] | None = None
    ) -> UpdateReport:
        """Sequential scalar updates, one per sonar that heard an echo, each behind a χ² gate.

        `ranges_m` follows the chair's sensor order; None is no echo. When
        `use_encoder_pose_rows` is set and `encoder_pose` is given, the paper's
        z1..z3 are applied first.
        """
        if len(ranges_m) != len(self._mounts):
            raise ValueError(f"{len(ranges_m)} ranges for {len(self._mounts)} sensors")
        if self.params.use_encoder_pose_rows and encoder_pose is not None:
            self.update_pose(encoder_pose)
        assoc = self.associate()  # from the predicted pose, before any row moves it
        outcomes: list[Outcome] = []
        nis: list[float | None] = []
        expected: list[float | None] = []
        segs: list[int | None] = []
        for i, z in enumerate(ranges_m):
            status, j, plane, r1 = assoc[i]
            segs.append(j)
            expected.append(r1)
            if z is None:
                outcomes.append("no_echo")
                nis.append(None)
                continue
            if not (math.isfinite(z) and z >= 0.0):
                outcomes.append("invalid")
                nis.append(None)
                continue
            if status != "used" or plane is None:
                outcomes.append(status)
                nis.append(None)
                continue
            if z > self.params.max_used_range_m:
                # at the edge of its range a sonar's cone is widest and its echo weakest: with a
                # wide covariance such a reading of another wall passed the gate and carried the
                # estimate 2 m away in one cycle (the soak, seed 2, t = 225 s)
                outcomes.append("far")
                nis.append(None)
                continue
            # Re-linearise at the current (sequentially updated) state.
            d, h = range_model(self._x, self._mounts[i], plane, self._half_list[i])
            ok, v = self._scalar_update(h, float(z) - d, self._r[i], gate=True)
            outcomes.append("used" if ok else "gate")
            nis.append(v)
        return UpdateReport(tuple(outcomes), tuple(nis), tuple(expected), tuple(segs))

    # -- health -----------------------------------------------------------------
    def _keep_spd(self) -> None:
        p00, p01, p02, p11, p12, p22 = self._p
        m2 = p00 * p11 - p01 * p01
        det = p00 * (p11 * p22 - p12 * p12) - p01 * (p01 * p22 - p12 * p02) + p02 * (p01 * p12 - p11 * p02)
        floor = self.params.min_variance
        if p00 > floor and m2 > floor * floor and det > floor**3 and math.isfinite(det):
            return
        m = self.cov
        if not np.all(np.isfinite(m)):
            raise FloatingPointError("EKF covariance is not finite")
        vals, vecs = np.linalg.eigh(m)
        m = (vecs * np.maximum(vals, floor)) @ vecs.T
        self._p = [float(m[0, 0]), float(m[0, 1]), float(m[0, 2]), float(m[1, 1]), float(m[1, 2]), float(m[2, 2])]

    def nees(self, truth: Sequence[float]) -> float:
        """Normalised estimation error squared against a known true pose (heading wrapped)."""
        e = np.array([truth[0] - self._x[0], truth[1] - self._x[1], wrap_angle(truth[2] - self._x[2])])
        return float(e @ np.linalg.solve(self.cov, e))
