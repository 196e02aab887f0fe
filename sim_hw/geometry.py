"""Vectorised 2-D geometry of the emulated world: sonar cones against surfaces, the footprint against obstacles.

Surfaces are plain numpy arrays: segments ``(N, 4)`` as x1, y1, x2, y2 (walls,
known polygon edges, unmapped polygon edges), circles ``(M, 3)`` as x, y, r,
and "edge points" ``(K, 2)``: the corners and free wall ends, which scatter
sound back from any direction (see docs/chair-and-world.md, sonar model).
Every query runs over all surfaces at once; nothing loops in Python over
surfaces.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Two segments meeting at less than this angle are one straight wall: their
# junction is not a corner and does not echo.
_COLLINEAR_RAD = math.radians(5.0)
_SAME_POINT_M = 1e-6


@dataclass(frozen=True)
class Echo:
    """The nearest surface a sonar cone hears: range, surface name, incidence at the echo point."""

    range_m: float
    name: str
    incidence_rad: float


@dataclass(frozen=True, eq=False)
class Surfaces:
    """Every surface of a world, as arrays, with a name per row (for collision reports)."""

    segments: np.ndarray  # (N, 4) x1, y1, x2, y2
    segment_names: tuple[str, ...]
    circles: np.ndarray  # (M, 3) x, y, r
    circle_names: tuple[str, ...]
    edge_points: np.ndarray  # (K, 2) corners and free ends
    edge_names: tuple[str, ...]
    # Derived by build_surfaces for the cone query: the "reflectors", i.e. the
    # segments followed by the edge points as zero-length segments, in
    # contiguous columns.
    x1: np.ndarray
    y1: np.ndarray
    x2: np.ndarray
    y2: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    neg_inv_length2: np.ndarray  # -1 / |p2 - p1|^2 (0 for an edge point)
    nx: np.ndarray  # unit normal (0 for an edge point)
    ny: np.ndarray
    diffuse: np.ndarray  # True for edge points: heard at any incidence
    reflector_names: tuple[str, ...]
    p1: np.ndarray  # (2, R): rows x1, y1 (the same numbers as x1, y1)
    p2: np.ndarray  # (2, R): rows x2, y2
    # For the footprint query, the segments alone (the first N reflectors):
    ends: np.ndarray  # (2, 2, N): [[x1, x2], [y1, y2]]
    inv_length2: np.ndarray  # (N,) 1 / |p2 - p1|^2

    @property
    def count(self) -> int:
        """Number of surfaces (segments + circles)."""
        return len(self.segments) + len(self.circles)


def build_surfaces(
    segments: Sequence[tuple[tuple[float, float], tuple[float, float], str]],
    circles: Sequence[tuple[float, float, float, str]] = (),
) -> Surfaces:
    """Surfaces from named segments ``((x1, y1), (x2, y2), name)`` and circles ``(x, y, r, name)``.

    Edge points are found here: every segment end that is not the junction of
    two collinear segments (a straight wall drawn in two pieces). The same
    segments and circles give the same (read-only) Surfaces as the last few
    calls did: every run of a process in one world shares them.
    """
    return _built(
        tuple((float(a[0]), float(a[1]), float(b[0]), float(b[1]), str(name)) for a, b, name in segments),
        tuple((float(x), float(y), float(r), str(name)) for x, y, r, name in circles),
    )


@functools.lru_cache(maxsize=8)
def _built(segments: tuple[tuple[float, float, float, float, str], ...],
           circles: tuple[tuple[float, float, float, str], ...]) -> Surfaces:
    """`build_surfaces` of segments and circles as plain tuples, kept for the last few."""
    return _build_surfaces([((x1, y1), (x2, y2), name) for x1, y1, x2, y2, name in segments], circles)


def _build_surfaces(
    segments: Sequence[tuple[tuple[float, float], tuple[float, float], str]],
    circles: Sequence[tuple[float, float, float, str]],
) -> Surfaces:
    """`build_surfaces` anew, its arrays read-only."""
    seg = np.array([[a[0], a[1], b[0], b[1]] for a, b, _ in segments], dtype=float).reshape(-1, 4)
    names = tuple(name for _, _, name in segments)
    circ = np.array([[x, y, r] for x, y, r, _ in circles], dtype=float).reshape(-1, 3)
    circ_names = tuple(name for *_, name in circles)
    points: list[tuple[float, float]] = []
    point_names: list[str] = []
    for i in range(len(seg)):
        for end in (0, 1):
            p = seg[i, 2 * end : 2 * end + 2]
            if _is_edge(seg, i, p) and not any(math.dist(p, q) < _SAME_POINT_M for q in points):
                points.append((float(p[0]), float(p[1])))
                point_names.append(names[i])
    edges = np.array(points, dtype=float).reshape(-1, 2)
    deltas = seg[:, 2:] - seg[:, :2]
    length = np.hypot(deltas[:, 0], deltas[:, 1])
    if np.any(length < _SAME_POINT_M):
        raise ValueError("a segment has zero length")
    k = len(edges)
    column = np.ascontiguousarray
    zeros = np.zeros(k)
    surfaces = Surfaces(
        seg,
        names,
        circ,
        circ_names,
        edges,
        tuple(point_names),
        column(np.concatenate([seg[:, 0], edges[:, 0]])),
        column(np.concatenate([seg[:, 1], edges[:, 1]])),
        column(np.concatenate([seg[:, 2], edges[:, 0]])),
        column(np.concatenate([seg[:, 3], edges[:, 1]])),
        np.concatenate([deltas[:, 0], zeros]),
        np.concatenate([deltas[:, 1], zeros]),
        np.concatenate([-1.0 / (length * length), zeros]),
        np.concatenate([-deltas[:, 1] / length, zeros]),
        np.concatenate([deltas[:, 0] / length, zeros]),
        np.concatenate([np.zeros(len(seg), dtype=bool), np.ones(k, dtype=bool)]),
        names + tuple(point_names),
        np.stack([np.concatenate([seg[:, 0], edges[:, 0]]), np.concatenate([seg[:, 1], edges[:, 1]])]),
        np.stack([np.concatenate([seg[:, 2], edges[:, 0]]), np.concatenate([seg[:, 3], edges[:, 1]])]),
        np.array([[seg[:, 0], seg[:, 2]], [seg[:, 1], seg[:, 3]]]).reshape(2, 2, -1),
        -(-1.0 / (length * length)),
    )
    for value in vars(surfaces).values():
        if isinstance(value, np.ndarray):
            value.flags.writeable = False  # shared by every world built on these surfaces
    return surfaces


def _is_edge(seg: np.ndarray, i: int, p: np.ndarray) -> bool:
    """True unless point `p` (an end of segment i) only joins segment i to collinear segments."""
    d_i = seg[i, 2:] - seg[i, :2]
    joined = False
    for j in range(len(seg)):
        if j == i:
            continue
        for end in (0, 1):
            if math.dist(p, seg[j, 2 * end : 2 * end + 2]) < _SAME_POINT_M:
                d_j = seg[j, 2:] - seg[j, :2]
                cross = abs(d_i[0] * d_j[1] - d_i[1] * d_j[0])
                angle = math.asin(min(1.0, cross / (np.linalg.norm(d_i) * np.linalg.norm(d_j))))
                if angle >= _COLLINEAR_RAD:
                    return True
                joined = True
    return not joined


# Sonar cone -------------------------------------------------------------------


def cone_echo(
    surfaces: Surfaces,
    apex_x: float,
    apex_y: float,
    heading: float,
    half_angle: float,
    max_range: float,
    specular_angle: float,
    edge_echoes: bool = True,
) -> Echo | None:
    """The nearest surface point inside the cone (apex, heading ± half_angle, up to max_range) that echoes.

    For each segment the nearest point of it inside the cone is found (the
    foot of the perpendicular, clamped to the part of the segment inside the
    cone); a segment is heard only if the incidence there — the angle between
    the ray and the surface normal, the smallest incidence of any of its points
    inside the cone — is at most `specular_angle`. Circles likewise (incidence
    0 when the circle's nearest point is inside the cone). Edge points echo at
    any incidence when `edge_echoes`. The nearest such candidate whose path
    from the apex no other surface crosses is the echo. Requires
    half_angle < π/2. One cone of `cone_echoes`.
    """
    return cone_echoes(surfaces, [(apex_x, apex_y, heading, half_angle, max_range)], specular_angle, edge_echoes)[0]


def cone_echoes(
    surfaces: Surfaces,
    cones: Sequence[tuple[float, float, float, float, float]],
    specular_angle: float,
    edge_echoes: bool = True,
) -> list[Echo | None]:
    """`cone_echo` of several cones ``(apex_x, apex_y, heading, half_angle, max_range)`` at once.

    The surfaces are tested against all the cones in one pass of (cones x
    surfaces) arrays, so a sweep of the sonars costs about what one cone
    does. Every operation is elementwise (or one stacked 2x2 product per
    cone, which numpy computes as it would for that cone alone), so each
    answer is bit for bit the one cone's own.
    """
    k = len(cones)
    if k == 0:
        return []
    cos2_spec = math.cos(specular_angle) ** 2
    rows = []  # per cone: c, s, lx, ly, rx, ry, la, lb, ra, rb, range2
    for apex_x, apex_y, heading, half_angle, max_range in cones:
        c, s = math.cos(heading), math.sin(heading)
        ch, sh = math.cos(half_angle), math.sin(half_angle)
        # The two boundary rays: left (heading + half) and right (heading - half).
        lx, ly = c * ch - s * sh, s * ch + c * sh
        rx, ry = c * ch + s * sh, s * ch - c * sh
        slope = sh / ch
        # Inside the cone <=> left of the right ray and right of the left ray; for
        # a point at p - apex = (ex, ey) both tests are linear in (ex, ey):
        # ex * a + ey * b >= 0.
        rows.append((c, s, lx, ly, rx, ry, slope * c + s, slope * s - c, slope * c - s, slope * s + c,
                     max_range * max_range))
    # No division below can be by zero (numpy would warn): each denominator
    # that can vanish gets 1 added where it does, and the masks make that
    # value irrelevant.
    has_segments = len(surfaces.x1) > 0
    if has_segments:
        # Both ends of every reflector relative to each apex, as (K, 2, R) rows of
        # x and y, and both cone tests at both ends by one (stacked) product each.
        apex = np.array([[[cone[0]], [cone[1]]] for cone in cones])
        tests = np.array([[[row[6], row[7]], [row[8], row[9]]] for row in rows])
        e1 = surfaces.p1 - apex
        s1 = tests @ e1  # [:, 0] left test, [:, 1] right test at p1
        s2 = tests @ (surfaces.p2 - apex)
        ex1, ey1 = e1[:, 0], e1[:, 1]
        # p(t) = p1 + t (p2 - p1) is inside the cone for t in [lo, hi].
        # With both ends outside the same boundary the "crossing" lies
        # outside [0, 1] (or is the negative test value itself when it is the
        # same at both ends, e.g. an edge point), so that lo > hi.
        span = s1 - s2
        crossing = s1 / (span + (span == 0.0))
        enter = (s1 < 0.0) * crossing
        leave = 1.0 - (s2 < 0.0) * (1.0 - crossing)
        lo = np.fmax(np.fmax(enter[:, 0], enter[:, 1]), 0.0)
        hi = np.fmin(np.fmin(leave[:, 0], leave[:, 1]), 1.0)
        dx, dy = surfaces.dx, surfaces.dy
        # The nearest point of the in-cone part: the foot of the perpendicular,
        # clamped (an edge point's foot is 0: the point itself).
        t = np.fmin(np.fmax((ex1 * dx + ey1 * dy) * surfaces.neg_inv_length2, lo), hi)
        qx = ex1 + t * dx
        qy = ey1 + t * dy
        dist2 = qx * qx + qy * qy
        # The normal component of q is the same all along the segment: the
        # perpendicular distance. cos(incidence) = |perp| / |q|.
        perp = ex1 * surfaces.nx + ey1 * surfaces.ny
        perp2 = perp * perp
        specular = perp2 >= (cos2_spec * (1.0 - 1e-12)) * dist2
        if edge_echoes:
            specular |= surfaces.diffuse
        in_cone = lo <= hi
        range2 = np.array([[row[10]] for row in rows])
        heard = in_cone & (dist2 <= range2) & specular
        seg_d_all = np.where(heard, dist2, np.inf)
    circ = surfaces.circles
    has_circles = len(circ) > 0
    if has_circles:
        apex_x = np.array([[cone[0]] for cone in cones])
        apex_y = np.array([[cone[1]] for cone in cones])
        half = np.array([[cone[3]] for cone in cones])
        c = np.array([[row[0]] for row in rows])
        s = np.array([[row[1]] for row in rows])
        vx = circ[:, 0] - apex_x
        vy = circ[:, 1] - apex_y
        r = circ[:, 2]
        dc = np.maximum(np.hypot(vx, vy), 1e-12)
        along = vx * c + vy * s
        across = vy * c - vx * s
        beta = np.abs(np.arctan2(across, along))
        gamma = np.arcsin(np.minimum(r / dc, 1.0))
        inside_axis = beta <= half
        # Circle straddling the cone's edge: the nearest in-cone point is on the
        # boundary ray on the circle's side.
        left = across >= 0
        ex = np.where(left, np.array([[row[2]] for row in rows]), np.array([[row[4]] for row in rows]))
        ey = np.where(left, np.array([[row[3]] for row in rows]), np.array([[row[5]] for row in rows]))
        proj = vx * ex + vy * ey
        disc = r * r - (dc * dc - proj * proj)
        edge_ok = (~inside_axis) & (beta - gamma <= half) & (disc >= 0) & (proj > 0)
        root = np.sqrt(np.maximum(disc, 0.0))
        edge_dist = proj - root
        # Incidence at that point: ray e against the normal (q - centre) / r.
        edge_cos = np.abs((edge_dist * ex - vx) * ex + (edge_dist * ey - vy) * ey) / r
        dist = np.where(inside_axis, np.maximum(dc - r, 0.0), edge_dist)
        cos_inc_all = np.where(inside_axis | (dc <= r), 1.0, np.minimum(edge_cos, 1.0))
        dist = np.where(dc <= r, 0.0, dist)
        max_range = np.array([[cone[4]] for cone in cones])
        heard_c = (inside_axis | edge_ok | (dc <= r)) & (dist <= max_range)
        heard_c &= cos_inc_all >= math.cos(specular_angle) - 1e-12
        circ_d_all = np.where(heard_c, dist * dist, np.inf)
        # The echo point, relative to the apex: towards the centre, or along the edge ray.
        ux_all = np.where(inside_axis, vx / dc, ex)
        uy_all = np.where(inside_axis, vy / dc, ey)

    # Per cone: nearest candidate first; a candidate whose ray from the sensor
    # is crossed by another surface is hidden behind it and dropped. Only a
    # segment in the beam and nearer can cross that ray, and only one that is
    # not a candidate any more (silent, or itself hidden and dropped): a live
    # candidate nearer would have been taken first. That gate spares the
    # crossing test in the common case.
    echoes: list[Echo | None] = []
    for i, (apex_x, apex_y, *_) in enumerate(cones):
        if has_segments:
            seg_d, cone_in, cone_d2, cone_ex, cone_ey = seg_d_all[i], in_cone[i], dist2[i], ex1[i], ey1[i]
        if has_circles:
            circ_d, ux, uy, cos_inc = circ_d_all[i], ux_all[i], uy_all[i], cos_inc_all[i]
        while True:
            i_seg = int(seg_d.argmin()) if has_segments else -1
            i_circ = int(circ_d.argmin()) if has_circles else -1
            d_seg = seg_d[i_seg] if i_seg >= 0 else math.inf
            d_circ = circ_d[i_circ] if i_circ >= 0 else math.inf
            if d_seg == math.inf and d_circ == math.inf:
                echoes.append(None)
                break
            if d_seg <= d_circ:
                px, py = float(qx[i, i_seg]), float(qy[i, i_seg])
                blockers = cone_in & (cone_d2 < d_seg) & (seg_d == math.inf)
                if _hidden(surfaces, cone_ex, cone_ey, blockers, px, py, i_seg, -1, apex_x, apex_y):
                    seg_d[i_seg] = math.inf
                    continue
                inc = 0.0
                if d_seg > 0 and not surfaces.diffuse[i_seg]:
                    inc = math.acos(min(1.0, math.sqrt(float(perp2[i, i_seg] / d_seg))))
                echoes.append(Echo(math.sqrt(float(d_seg)), surfaces.reflector_names[i_seg], inc))
                break
            length = math.sqrt(float(d_circ))
            px, py = length * float(ux[i_circ]), length * float(uy[i_circ])
            if has_segments:
                blockers = cone_in & (cone_d2 < d_circ) & (seg_d == math.inf)
                hidden = _hidden(surfaces, cone_ex, cone_ey, blockers, px, py, -1, i_circ, apex_x, apex_y)
            else:
                hidden = _hidden(surfaces, None, None, None, px, py, -1, i_circ, apex_x, apex_y)
            if hidden:
                circ_d[i_circ] = math.inf
                continue
            echoes.append(Echo(length, surfaces.circle_names[i_circ], math.acos(float(cos_inc[i_circ]))))
            break
    return echoes


def _hidden(
    surfaces: Surfaces,
    ex1: np.ndarray | None,
    ey1: np.ndarray | None,
    blockers: np.ndarray | None,
    qx: float,
    qy: float,
    own_reflector: int,
    own_circle: int,
    apex_x: float,
    apex_y: float,
) -> bool:
    """Whether the open ray from the apex to q (relative to the apex) crosses a segment or a circle.

    Crossings at q itself (the surface q is on, segments meeting there) do
    not count; neither does the candidate's own circle. Segments are tested
    only if some segment is flagged in `blockers` (could cross the ray).
    """
    n = len(surfaces.segments)
    if n and ex1 is not None and ey1 is not None and blockers is not None and blockers[:n].any():
        ex, ey = ex1[:n], ey1[:n]
        dx, dy = surfaces.dx[:n], surfaces.dy[:n]
        denom = qx * dy - qy * dx  # cross(q, d); 0 for a segment parallel to the ray
        flat = denom == 0.0
        denom = denom + flat
        t = (ex * dy - ey * dx) / denom  # along the ray, 1 = at q
        u = (ex * qy - ey * qx) / denom  # along the segment
        crossing = (t > 1e-9) & (t < 1.0 - 1e-9) & (u >= 0.0) & (u <= 1.0) & ~flat
        if 0 <= own_reflector < n:
            crossing[own_reflector] = False
        if crossing.any():
            return True
    circ = surfaces.circles
    if len(circ):
        vx = circ[:, 0] - apex_x
        vy = circ[:, 1] - apex_y
        q2 = qx * qx + qy * qy
        along = np.clip((vx * qx + vy * qy) / q2, 0.0, 1.0) if q2 > 0 else np.zeros(len(circ))
        gap2 = (vx - along * qx) ** 2 + (vy - along * qy) ** 2
        blocking = gap2 < circ[:, 2] ** 2 * (1.0 - 1e-9)
        if own_circle >= 0:
            blocking[own_circle] = False
        if blocking.any():
            return True
    return False


# Footprint ----------------------------------------------------------------------


@dataclass(frozen=True)
class Footprint:
    """The chair's rectangle in the body frame: x in [-back, front], y in [-half_width, half_width]."""

    front: float
    back: float
    half_width: float

    @property
    def half_diagonal(self) -> float:
        """Half the rectangle's diagonal: no point of it is farther than this from every corner."""
        return 0.5 * math.hypot(self.front + self.back, 2.0 * self.half_width)

    @property
    def reach(self) -> float:
        """Distance from the body origin to the farthest corner: bounds any point's motion per radian."""
        return math.hypot(max(self.front, self.back), self.half_width)


def _to_body(x: np.ndarray, y: np.ndarray, pose: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    px, py, theta = pose
    c, s = math.cos(theta), math.sin(theta)
    dx, dy = x - px, y - py
    return dx * c + dy * s, -dx * s + dy * c


def _box_distance(bx: np.ndarray, by: np.ndarray, fp: Footprint) -> np.ndarray:
    """Distance of body-frame points to the rectangle (0 inside)."""
    ox = np.maximum(np.maximum(-fp.back - bx, bx - fp.front), 0.0)
    oy = np.maximum(np.abs(by) - fp.half_width, 0.0)
    return np.hypot(ox, oy)


_CORNERS: dict[Footprint, tuple[np.ndarray, np.ndarray, float]] = {}
# (footprint, its _corners()) of the last call: the one footprint a run asks about, found without hashing
# (one tuple, swapped whole, so a thread never sees one footprint with another's corners)
_last_corners: tuple[Footprint | None, tuple[np.ndarray, np.ndarray, float] | None] = (None, None)


def _corners(fp: Footprint) -> tuple[np.ndarray, np.ndarray, float]:
    """The rectangle's four corners as (4, 1) columns of x and y, and its half diagonal (made once per
    footprint)."""
    global _last_corners
    last_fp, last = _last_corners
    if last_fp is fp and last is not None:
        return last
    corners = _CORNERS.get(fp)
    if corners is None:
        corners = _CORNERS[fp] = (
            np.array([fp.front, fp.front, -fp.back, -fp.back])[:, None],
            np.array([fp.half_width, -fp.half_width, fp.half_width, -fp.half_width])[:, None],
            fp.half_diagonal,
        )
    _last_corners = (fp, corners)
    return corners


def _segments_hit_box(start: np.ndarray, delta: np.ndarray, fp: Footprint) -> np.ndarray:
    """Which body-frame segments (start (2, N) rows x, y; delta = end - start) intersect the rectangle:
    Liang-Barsky clipping against the four slabs at once (the entering and leaving bounds are a max and
    a min, so the slabs' order does not matter)."""
    p = np.concatenate([-delta, delta])  # -dx, -dy, dx, dy
    q = np.concatenate([start + np.array([[fp.back], [fp.half_width]]), np.array([[fp.front], [fp.half_width]]) - start])
    parallel = p == 0
    ok = ~(parallel & (q < 0)).any(axis=0)
    # A segment all but parallel to a slab (a subnormal p) gives an infinite bound: the limit,
    # the same verdict as the parallel case, not an error.
    with np.errstate(over="ignore"):
        r = q / (p + parallel)
    lo = np.maximum(np.where(~parallel & (p < 0), r, -np.inf).max(axis=0), 0.0)
    hi = np.minimum(np.where(~parallel & (p > 0), r, np.inf).min(axis=0), 1.0)
    return ok & (lo <= hi)


def footprint_contact(surfaces: Surfaces, fp: Footprint, pose: tuple[float, float, float]) -> str | None:
    """Name of a surface the footprint at `pose` touches or overlaps (the closest one), or None."""
    clearance, name = footprint_clearance(surfaces, fp, pose)
    return name if clearance <= 0.0 else None


def footprint_clearance(surfaces: Surfaces, fp: Footprint, pose: tuple[float, float, float]) -> tuple[float, str]:
    """(distance from the footprint at `pose` to the nearest surface, its name); 0 when touching."""
    best = math.inf
    name = ""
    n = len(surfaces.segments)
    if n:
        # Both ends of every segment at once: rows x (x1, x2) and y (y1, y2), each (2, N).
        bx, by = _to_body(surfaces.ends[0], surfaces.ends[1], pose)
        ends = _box_distance(bx, by, fp)
        ends = np.minimum(ends[0], ends[1])
        x1, y1 = bx[0], by[0]
        # The box's corners against each segment (the length is the world frame's).
        cx, cy, half_diagonal = _corners(fp)
        dx, dy = bx[1] - x1, by[1] - y1
        t = ((cx - x1) * dx + (cy - y1) * dy) * surfaces.inv_length2
        t = np.minimum(np.maximum(t, 0.0), 1.0)
        corners = np.hypot(x1 + t * dx - cx, y1 + t * dy - cy).min(axis=0)
        d = np.minimum(ends, corners)
        i = int(d.argmin())
        best, name = float(d[i]), surfaces.segment_names[i]
        # Every point of the box is within half a diagonal of a corner, so a
        # segment crossing it passes that close to one: only then clip.
        if best <= half_diagonal:
            hit = _segments_hit_box(np.array([x1, y1]), np.array([dx, dy]), fp)
            if hit.any():
                return 0.0, surfaces.segment_names[int(np.argmax(hit))]
    circ = surfaces.circles
    if len(circ):
        bx, by = _to_body(circ[:, 0], circ[:, 1], pose)
        d = _box_distance(bx, by, fp) - circ[:, 2]
        i = int(np.argmin(d))
        if d[i] < best:
            best, name = float(d[i]), surfaces.circle_names[i]
    return max(best, 0.0), name
