"""The route planner's fast paths give exactly what the plain computations they replace gave.

Equal means equal: the same floats bit for bit. The references are the
planner's earlier code, kept here only to compare against: a k-d tree query
per cell of the echoes' window (the clearance, the skip rule's cells an echo
that went raised), the rectangle's poses and the route's samples a leg at a
time, a planner built afresh for each plan.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from wheelchaird.route import Route, RoutePlanner, _code
from wheelchaird.route_fit import FootprintCheck
from wheelchaird.route_grid import ClearanceGrid

ROOM = np.array([[0.0, 0.0, 8.0, 0.0], [8.0, 0.0, 8.0, 6.0], [8.0, 6.0, 0.0, 6.0], [0.0, 6.0, 0.0, 0.0],
                 [4.0, 0.0, 4.0, 2.55], [4.0, 3.45, 4.0, 6.0]])


def _with_obstacles_by_tree(grid: ClearanceGrid, pts: np.ndarray, radius_m: float) -> np.ndarray:
    """Every cell of the points' window asks a k-d tree for its nearest point within reach."""
    clear = grid.clearance.copy()
    reach = grid.cap_m + radius_m
    x0, x1, y0, y1 = grid.window(pts.min(axis=0) - reach, pts.max(axis=0) + reach)
    if x0 >= x1 or y0 >= y1:
        return clear
    gx, gy = np.meshgrid(grid.xs[x0:x1], grid.ys[y0:y1])
    d, _ = cKDTree(pts).query(np.column_stack([gx.ravel(), gy.ravel()]), distance_upper_bound=reach)
    block = clear[y0:y1, x0:x1]
    np.minimum(block, np.maximum(d.reshape(block.shape) - radius_m, 0.0), out=block)
    return clear


@pytest.mark.parametrize("radius_m", [0.05, 0.0, 0.13])
@pytest.mark.parametrize("origin", [0.0, 0.0123, -0.37])
def test_echo_clearance_by_stamps_is_the_k_d_trees_bit_for_bit(radius_m: float, origin: float) -> None:
    """Clusters and scatters of echoes, snapped to half a cell or not, inside the room, at its walls
    beyond the grid's edge (the window clipped) and far off it, on grids whose origin is off the half-cell
    lattice: the stamped squares give the same clearance as the k-d tree's query, float for float."""
    planner = RoutePlanner(ROOM + origin, [])
    grid = planner.grid
    rng = np.random.default_rng(int(1000 * (radius_m + origin)) % 97)
    lo = grid.origin - 1.5
    hi = grid.origin + grid.cell_m * np.array([grid.nx, grid.ny]) + 1.5
    for k in range(120):
        centre = rng.uniform(lo, hi)
        pts = centre + rng.normal(0.0, rng.uniform(0.02, 2.5), (int(rng.integers(1, 50)), 2))
        if k % 2:
            pts = np.rint(pts / (grid.cell_m / 2.0)) * (grid.cell_m / 2.0)
        if k % 7 == 3:  # one echo remembered from far off the map (a pose that jumped): the window bounds the work
            pts = np.vstack([pts, [[1.0e5, -3.0e4]]])
        got = grid.with_obstacles(pts, radius_m)
        want = _with_obstacles_by_tree(grid, pts, radius_m)
        assert got.tobytes() == want.tobytes(), f"case {k}: {np.argwhere(got != want)[:5]}"
        assert grid.clearance.flags.writeable is False


def _poses_leg_by_leg(check: FootprintCheck, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The poses as the planner first built them: a leg's arrays at a time."""
    rows: list[np.ndarray] = []
    arcs: list[np.ndarray] = []
    s0 = 0.0
    heading_prev = None
    for a, b in zip(points[:-1], points[1:]):
        d = b - a
        length = float(np.hypot(*d))
        if length < 1e-9:
            continue
        h = math.atan2(d[1], d[0])
        if heading_prev is not None:
            turn = float((np.asarray(h - heading_prev) + math.pi) % (2.0 * math.pi) - math.pi)
            k = int(abs(turn) // check.turn_step) + 1
            f = np.linspace(0.0, 1.0, k + 1)[1:-1]
            rows.append(np.column_stack([np.full(len(f), a[0]), np.full(len(f), a[1]), heading_prev + f * turn]))
            arcs.append(np.full(len(f), s0))
        t = np.arange(0.0, length, check.step_m)
        rows.append(np.column_stack([a[0] + d[0] * t / length, a[1] + d[1] * t / length, np.full(len(t), h)]))
        arcs.append(s0 + t)
        s0 += length
        heading_prev = h
    if heading_prev is not None:
        rows.append(np.array([[points[-1][0], points[-1][1], heading_prev]]))
        arcs.append(np.array([s0]))
    if not rows:
        return np.zeros((0, 3)), np.zeros(0)
    return np.concatenate(rows), np.concatenate(arcs)


def test_the_rectangles_poses_built_at_once_are_those_built_leg_by_leg() -> None:
    """Random polylines (on the grid's lattice or not, with zero and near-zero legs, sharp turns and
    none): the same poses and arc lengths, float for float."""
    planner = RoutePlanner(ROOM, [])
    check = planner.fit
    rng = np.random.default_rng(3)
    for k in range(600):
        n = int(rng.integers(1, 14))
        pts = rng.uniform(0.0, 8.0, (n, 2))
        if k % 3 == 0:
            pts = np.rint(pts / 0.1) * 0.1
        if k % 5 == 0 and n > 2:
            pts[1] = pts[0]  # a leg of length 0
        if k % 7 == 0 and n > 2:
            pts[2] = pts[1] + 1e-10  # one under the 1e-9 m a leg needs
        if k % 11 == 0 and n > 2:
            pts[2] = pts[1] + (pts[1] - pts[0])  # straight on: no turn rows
        got, want = check.poses(pts), _poses_leg_by_leg(check, pts)
        assert got[0].shape == want[0].shape and got[0].tobytes() == want[0].tobytes(), f"case {k}"
        assert got[1].tobytes() == want[1].tobytes(), f"case {k}"


def test_a_planner_that_planned_before_plans_what_a_fresh_one_would() -> None:
    """The planner keeps what earlier plans worked out (string pulling's steps, the ways round
    echoes, the goal's field): along a walk to the goal with the echoes shifting a little each plan
    (as the remembered points do), some appearing on the route, some going, each route is the one a
    planner built for that plan alone makes, float for float."""
    walls = np.vstack([ROOM, [[2.0, 4.5, 2.0, 6.0], [6.0, 0.0, 6.0, 1.5]]])
    goal = (7.2, 5.2)
    kept = RoutePlanner(walls, [])
    rng = np.random.default_rng(8)
    start = np.array([0.7, 0.8])
    cluster = np.array([3.0, 2.8]) + rng.normal(0.0, 0.25, (20, 2))
    reused = 0
    for k in range(30):
        start = start + (np.array(goal) - start) * 0.06 + rng.normal(0.0, 0.03, 2)
        cluster = cluster + rng.normal(0.0, 0.02, cluster.shape)  # the estimate drifts: points move
        echoes = np.vstack([cluster[: 10 + k % 10], start + rng.normal(0.0, 0.6, (k % 4, 2))]) if k % 6 else None
        before = kept.pull_hits
        route = kept.plan(start, goal, echoes)
        fresh = RoutePlanner(walls, []).plan(start, goal, echoes)
        assert (route is None) == (fresh is None)
        if route is None:
            continue
        reused += kept.pull_hits > before
        assert route.points.tobytes() == fresh.points.tobytes(), f"plan {k}"
        assert route.misfit_m == fresh.misfit_m
        assert [g.point.tobytes() for g in route.gates] == [g.point.tobytes() for g in fresh.gates]
    assert reused > 0  # some plans took steps from earlier ones


_PULL_WALLS = np.vstack([ROOM, [[2.0, 4.5, 2.0, 6.0], [6.0, 0.0, 6.0, 1.5]]])


def _grid_path(planner: RoutePlanner) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points, cells (iy, ix), the map's clearance) of the grid path across `_PULL_WALLS`'s room,
    as `plan` hands them to string pulling."""
    start, goal = np.array([0.7, 0.8]), np.array([7.2, 5.2])
    cells, clear = planner._cells(start, goal, None)[:2]
    ij = np.column_stack(np.divmod(np.asarray(cells), planner.nx))
    pts = planner.origin + planner.settings.cell_m * ij[:, ::-1].astype(float)
    pts[0], pts[-1] = start, goal
    return pts, ij, clear


def test_string_pulling_reuses_a_step_only_where_the_clearance_it_read_is_the_same() -> None:
    """The same grid path pulled on the map's clearance, then with an echo somewhere along it (the
    cells an earlier step read now lower, or not): what a planner that pulled before keeps is what
    a fresh planner keeps, and the echoes do change some of the strings."""
    walls = _PULL_WALLS
    kept = RoutePlanner(walls, [])
    pts, ij, clear = _grid_path(kept)
    plain = kept._pull_string(pts, ij, clear)
    rng = np.random.default_rng(4)
    changed = 0
    for k in range(40):
        at = pts[int(rng.integers(len(pts) // 3, len(pts)))] + rng.normal(0.0, 0.4, 2)
        lowered = kept.grid.with_obstacles(at + rng.normal(0.0, 0.05, (3, 2)), kept.settings.obstacle_radius_m)
        kept._pull_string(pts, ij, clear if k % 2 else lowered)  # the map's steps, or these echoes', kept
        got = kept._pull_string(pts, ij, lowered)
        want = RoutePlanner(walls, [])._pull_string(pts, ij, lowered)
        assert got.tobytes() == want.tobytes(), f"echo {k} at {at}"
        changed += got.shape != plain.shape or got.tobytes() != plain.tobytes()
    assert changed > 0


def test_string_pulling_sees_one_lowered_cell_it_read() -> None:
    """One cell near the path lowered at a time (an echo's smallest footprint on the grid): a
    planner that pulled the string on the map's clearance keeps a step only if that cell is not one
    the step read, and its string is always a fresh planner's. Many echo points at once would lower
    cells of every kind together and hide a kind of read the memo forgot to record."""
    kept, fresh = RoutePlanner(_PULL_WALLS, []), RoutePlanner(_PULL_WALLS, [])
    pts, ij, clear = _grid_path(kept)
    plain = kept._pull_string(pts, ij, clear)
    rng = np.random.default_rng(13)
    changed = 0
    for k in range(600):
        kept._pull_string(pts, ij, clear)  # the map's steps kept
        lowered = clear.copy()
        # a cell of the path itself every third time (its clearance sets the lines' need), else near it
        iy, ix = ij[int(rng.integers(len(ij)))] + (rng.integers(-3, 4, 2) if k % 3 else 0)
        iy, ix = min(max(int(iy), 0), kept.ny - 1), min(max(int(ix), 0), kept.nx - 1)
        lowered[iy, ix] *= rng.uniform(0.0, 0.9)
        got = kept._pull_string(pts, ij, lowered)
        fresh._pulls.clear()
        want = fresh._pull_string(pts, ij, lowered)
        assert got.tobytes() == want.tobytes(), f"cell {k} at ({iy}, {ix})"
        changed += got.shape != plain.shape or got.tobytes() != plain.tobytes()
    assert kept.pull_hits > 0 and changed > 0  # steps were kept, and some cells did change the string


def _judge_by_tree(planner: RoutePlanner, route: Route, obstacles: np.ndarray) -> str:
    """`RoutePlanner.judge` as it was: echo codes through `_obstacles`, the points that went
    asked of a k-d tree for every cell of their window."""
    basis = route.basis
    obs = planner._snap(obstacles)[1]  # the snapped points, coded again
    codes = np.unique(_code(np.rint(obs / (planner.settings.cell_m / 2.0)))) if obs is not None else np.zeros(0, np.int64)
    added = np.setdiff1d(codes, basis.codes, assume_unique=True)
    if len(added):
        d, _ = cKDTree(basis.near).query(planner._decode(added), distance_upper_bound=planner.touch_m)
        if np.any(np.isfinite(d)):
            return "changed"
    gone = np.setdiff1d(basis.codes, codes, assume_unique=True)
    if not len(gone):
        return "same"
    if not route.fits or basis.fallback:
        return "changed"
    pts = planner._decode(gone)
    reach = planner.grid.cap_m + planner.settings.obstacle_radius_m
    x0, x1, y0, y1 = planner.grid.window(pts.min(axis=0) - reach, pts.max(axis=0) + reach)
    gx, gy = np.meshgrid(np.arange(x0, x1), np.arange(y0, y1))
    centres = planner.origin + planner.settings.cell_m * np.column_stack([gx.ravel(), gy.ravel()])
    d, _ = cKDTree(pts).query(centres, distance_upper_bound=reach)
    rose = np.isfinite(d)
    sx, sy = basis.start
    bound = np.hypot(gx.ravel()[rose] - sx, gy.ravel()[rose] - sy) + basis.static.cost[
        gy.ravel()[rose] * planner.nx + gx.ravel()[rose]]
    if len(bound) and float(bound.min()) < basis.cost * (1.0 - 1e-9) - 1e-9:
        return "fell"
    return "same"


def _along_leg_by_leg(planner: RoutePlanner, legs: np.ndarray) -> np.ndarray:
    """The route's polyline every half cell at most, as the basis first sampled it."""
    along = [legs[:1]]
    for a, b in zip(legs[:-1], legs[1:]):
        n = max(int(math.ceil(float(np.hypot(*(b - a))) / (planner.settings.cell_m / 2.0))), 1)
        along.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(along)


def test_the_skip_rule_judges_as_it_did_with_the_k_d_tree() -> None:
    """Routes bent round a cluster of echoes, then echoes added beside them and forgotten (the bend
    among them): the verdict is the earlier judge's every time, each verdict occurs, and the
    route's sampled polyline (what a new echo's distance is read against) is the same floats."""
    walls = np.vstack([ROOM, [[2.0, 4.5, 2.0, 6.0], [6.0, 0.0, 6.0, 1.5]]])
    planner = RoutePlanner(walls, [])
    start, goal = (1.0, 1.2), (7.0, 4.6)
    rng = np.random.default_rng(21)
    seen = {"same": 0, "fell": 0, "changed": 0}
    for k in range(120):
        bend = np.array([3.2, 2.4]) + rng.normal(0.0, 0.15, (int(rng.integers(3, 12)), 2))
        elsewhere = rng.uniform([0.3, 0.3], [7.7, 5.7], (int(rng.integers(0, 8)), 2))
        before = np.concatenate([bend, elsewhere])
        route = planner.plan(start, goal, before)
        if route is None:
            continue
        samples = _along_leg_by_leg(planner, route.points)
        assert route.basis.near[: len(samples)].tobytes() == samples.tobytes()
        keep = np.ones(len(before), dtype=bool)
        if k % 4 == 1:
            keep[: len(bend)] = False
        elif k % 4 >= 2:
            keep[len(bend):] = rng.random(len(elsewhere)) > 0.5
        after = before[keep]
        if k % 4 in (0, 3):
            s_m = rng.uniform(0.5, route.length_m - 0.5)
            side = rng.choice([0.6, 1.2, 1.4, 2.0, 3.0]) * rng.choice([-1.0, 1.0])
            after = np.concatenate([after, (route.at(s_m) + [0.0, side])[None, :]])
        verdict = planner.judge(route, after)
        assert verdict == _judge_by_tree(planner, route, after), f"case {k}"
        seen[verdict] += 1
    assert min(seen.values()) > 0, seen


def _window_graph_by_masks(nx: int, wx: int, wy: int) -> tuple[np.ndarray, ...]:
    """A window's graph as `CostFields._window_graph` first built it: a mask per entry."""
    from wheelchaird.route_field import _OFFSETS
    ly, lx = np.divmod(np.arange(wx * wy), wx)
    dxs = np.array([o[0] for o in _OFFSETS])
    dys = np.array([o[1] for o in _OFFSETS])
    ok = (lx[:, None] + dxs >= 0) & (lx[:, None] + dxs < wx) & (ly[:, None] + dys >= 0) & (ly[:, None] + dys < wy)
    counts = ok.sum(axis=1)
    u = np.repeat(np.arange(wx * wy), counts)
    v = (np.arange(wx * wy)[:, None] + dys * wx + dxs)[ok]
    st = np.broadcast_to(np.hypot(dxs, dys), ok.shape)[ok]
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    return u, v.astype(np.int32), np.ascontiguousarray(st), indptr, ly * nx + lx


def test_a_windows_graph_is_the_one_built_entry_by_entry() -> None:
    from wheelchaird.route_field import CostFields
    fields = CostFields(97, 61)
    for wx, wy in [(1, 1), (1, 8), (8, 1), (2, 3), (8, 8), (16, 40), (56, 61), (97, 8)]:
        got = fields._window_graph(wx, wy)
        want = _window_graph_by_masks(97, wx, wy)
        for g, w in zip(got, want):
            assert g.dtype == w.dtype and g.tobytes() == w.tobytes(), (wx, wy)


def _pull_all_at_once(planner: RoutePlanner, pts: np.ndarray, ij: np.ndarray, clear: np.ndarray) -> np.ndarray:
    """String pulling as it was first written: each step's coarse lines at once, then its fine ones."""
    def lines_clear(p0: np.ndarray, ends: np.ndarray, need: np.ndarray) -> np.ndarray:
        step = planner.settings.cell_m / 2.0
        lengths = np.hypot(*(ends - p0).T)
        n = np.maximum(np.ceil(lengths / step).astype(int), 1) + 1
        line = np.repeat(np.arange(len(ends)), n)
        first = np.concatenate([[0], np.cumsum(n)[:-1]])
        t = (np.arange(int(n.sum())) - first[line]) / (n[line] - 1)
        xy = p0 + t[:, None] * (ends[line] - p0)
        c = np.rint((xy - planner.origin) / planner.settings.cell_m).astype(int)
        cx = np.clip(c[:, 0], 0, planner.nx - 1)
        cy = np.clip(c[:, 1], 0, planner.ny - 1)
        return np.logical_and.reduceat(clear[cy, cx] >= need[line] - 1e-9, first)

    need = np.minimum(clear[ij[:, 0], ij[:, 1]], planner.settings.prefer_m)
    kept, i, last = [0], 0, len(pts) - 1
    while i < last:
        floor = np.minimum.accumulate(need[i:])
        coarse = sorted({min(i + (1 << k), last) for k in range(1, max(last - i, 2).bit_length() + 1)})
        coarse = [j for j in coarse if j > i + 1]
        best = i + 1
        if coarse:
            cj = np.asarray(coarse)
            ok = lines_clear(pts[i], pts[cj], floor[cj - i])
            fail = int(np.argmin(ok)) if not ok.all() else len(cj)
            lo = int(cj[fail - 1]) if fail > 0 else i + 1
            hi = int(cj[fail]) if fail < len(cj) else None
            best = lo
            if hi is not None and hi - lo > 1:
                fj = np.arange(lo + 1, hi)
                fine = lines_clear(pts[i], pts[fj], floor[fj - i])
                held = int(np.argmin(fine)) if not fine.all() else len(fj)
                if held > 0:
                    best = int(fj[held - 1])
        kept.append(best)
        i = best
    return pts[kept]


def test_string_pulling_in_batches_keeps_the_points_all_lines_at_once_kept() -> None:
    """Grid paths from random starts round random echoes (the lines tried in growing batches,
    steps taken from earlier plans): the same polyline as each step's lines all sampled at once."""
    walls = np.vstack([ROOM, [[2.0, 4.5, 2.0, 6.0], [6.0, 0.0, 6.0, 1.5]]])
    planner = RoutePlanner(walls, [])
    goal = np.array([7.2, 5.2])
    rng = np.random.default_rng(6)
    for k in range(40):
        start = rng.uniform([0.4, 0.4], [5.5, 5.6])
        echoes = rng.uniform([0.5, 0.5], [7.5, 5.5]) + rng.normal(0.0, 0.3, (int(rng.integers(0, 25)), 2))
        found = planner._cells(start, goal, echoes if len(echoes) else None)
        if found is None:
            continue
        cells, clear = found.cells, found.clear
        ij = np.column_stack(np.divmod(np.asarray(cells), planner.nx))
        pts = planner.origin + planner.settings.cell_m * ij[:, ::-1].astype(float)
        pts[0], pts[-1] = start, goal
        got = planner._pull_string(pts, ij, clear)
        assert got.tobytes() == _pull_all_at_once(planner, pts, ij, clear).tobytes(), f"case {k}"


def test_a_fields_paths_read_after_others_are_those_walked_cell_by_cell() -> None:
    """Paths from many cells of a goal's field, in an order where most meet one read before: each is
    the walk along the next cells from its start to the goal (None where the goal is not reached)."""
    planner = RoutePlanner(ROOM, [])
    route = planner.plan((1.0, 1.0), (7.0, 5.0))
    assert route is not None
    field = planner.fields.cached((b"",), planner.cell_of((7.0, 5.0))[1] * planner.nx + planner.cell_of((7.0, 5.0))[0])
    assert field is not None
    rng = np.random.default_rng(2)
    for cell in rng.integers(0, planner.nx * planner.ny, 300).tolist():
        want = None
        if np.isfinite(field.cost[cell]):
            want = [cell]
            while want[-1] != field.goal:
                want.append(int(field.next_cell[want[-1]]))
        got = field.path(cell)
        assert got == want, cell
        if got is not None:
            got.append(-1)  # what a caller does with its list is no business of the field's


def _first_misfit_2d(check: FootprintCheck, points: np.ndarray, clear: np.ndarray, obstacles: np.ndarray | None,
                     radius_m: float) -> float | None:
    """`FootprintCheck.first_misfit` as it was: np.stack of the disc centres, np.clip and 2-D reads."""
    poses, arcs = check.poses(points)
    total = arcs[-1] if len(arcs) else 0.0
    keep = (arcs >= min(check.skip_m, total)) & (arcs <= max(total - check.skip_m, 0.0))
    poses, arcs = poses[keep], arcs[keep]
    if not len(poses):
        return None
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    xy = np.stack([poses[:, 0:1] + c[:, None] * check.body_x[None, :],
                   poses[:, 1:2] + s[:, None] * check.body_x[None, :]], axis=2).reshape(-1, 2)
    g = check.grid
    f = (xy - g.origin) / g.cell_m
    fx, fy = np.clip(f[:, 0], 0.0, g.nx - 1.000001), np.clip(f[:, 1], 0.0, g.ny - 1.000001)
    x0, y0 = fx.astype(int), fy.astype(int)
    tx, ty = fx - x0, fy - y0
    approx = (clear[y0, x0] * (1 - tx) + clear[y0, x0 + 1] * tx) * (1 - ty) + (
        clear[y0 + 1, x0] * (1 - tx) + clear[y0 + 1, x0 + 1] * tx) * ty
    need = check.radius + check.margin
    bad = approx < need
    unsure = (approx < need + g.cell_m) & (approx > 0.0)
    if np.any(unsure):
        idx = np.nonzero(unsure)[0]
        bad[idx] = check._exact(xy[idx], obstacles, radius_m) < need
    per_pose = bad.reshape(len(poses), len(check.body_x)).any(axis=1)
    return float(arcs[int(np.argmax(per_pose))]) if np.any(per_pose) else None


def test_the_rectangle_check_reads_the_grid_as_it_did() -> None:
    """Random routes through the door and round echoes, off the grid's edge too: the first misfit is
    the one the 2-D reads gave, and both fitting and misfitting routes occur."""
    planner = RoutePlanner(ROOM, [])
    rng = np.random.default_rng(17)
    seen = {"fits": 0, "misfit": 0}
    for k in range(150):
        pts = rng.uniform([-1.5, -1.5], [9.5, 7.5], (int(rng.integers(2, 7)), 2)) if k % 5 == 0 else \
            np.vstack([rng.uniform([0.8, 0.8], [3.2, 5.2]), [3.2, 3.0], [4.8, 3.0], rng.uniform([5.0, 0.8], [7.2, 5.2])])
        echoes = rng.uniform([0.5, 0.5], [7.5, 5.5], (int(rng.integers(0, 12)), 2)) if k % 2 else None
        clear, obs = planner.clearance(echoes), planner._snap(echoes)[1]
        got = planner.fit.first_misfit(pts, clear, obs, planner.settings.obstacle_radius_m)
        assert got == _first_misfit_2d(planner.fit, pts, clear, obs, planner.settings.obstacle_radius_m), f"case {k}"
        seen["fits" if got is None else "misfit"] += 1
    assert min(seen.values()) > 0, seen
