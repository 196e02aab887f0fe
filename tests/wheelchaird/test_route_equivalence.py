"""The route planner's fast paths give exactly what the plain computations they replace gave.

Equal means equal: the same floats bit for bit. The references are the
planner's earlier code (a k-d tree query per cell of the echoes' window),
kept here only to compare against.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from wheelchaird.route import RoutePlanner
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
