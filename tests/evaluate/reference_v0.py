"""Frozen oracles: the evaluation's footprint clearance and reference A* as they were before they were made fast.

`footprint_clearance_v0` measures every pose against every segment, in
blocks; `astar_v0` is the search with a dict of costs and the generator
test of the cells a move passes through. Kept only so that the tests can
check that the present ones give the same numbers and the same paths, bit
for bit.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from wheelchaird.evaluate.geometry import (
    Box,
    Scene,
    _point_box_distance,
    _to_body,
    points_in_polygon,
    segment_segment_distance,
)
from wheelchaird.evaluate.planner import GridPlanner

_CHUNK = 4096


def footprint_clearance_v0(scene: Scene, box: Box, poses: np.ndarray) -> np.ndarray:
    """Distance between the footprint at each pose (T, 3) and the nearest surface; 0 on contact."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    seg = scene.segments
    circles = np.asarray(scene.unmapped_circles, dtype=float).reshape(-1, 3)
    corners = box.corners
    edges = [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    out = np.full(len(poses), np.inf)
    for lo in range(0, len(poses), _CHUNK // 4):
        block = poses[lo : lo + _CHUNK // 4]
        best = np.full(len(block), np.inf)
        if len(seg):
            a = _to_body(seg[:, 0, :], block)
            b = _to_body(seg[:, 1, :], block)
            d = np.minimum(_point_box_distance(a, box), _point_box_distance(b, box))
            for e1, e2 in edges:
                d = np.minimum(d, segment_segment_distance(a, b, e1, e2))
            best = np.minimum(best, d.min(axis=1))
        if len(circles):
            centres = _to_body(circles[:, :2], block)
            best = np.minimum(best, (_point_box_distance(centres, box) - circles[None, :, 2]).min(axis=1))
        for poly in scene.solids:
            best = np.where(points_in_polygon(block[:, :2], poly), 0.0, best)
        out[lo : lo + len(block)] = best
    return np.maximum(out, 0.0)


def _moves_v0(width: int) -> list[tuple[int, float, tuple[int, ...]]]:
    """(flat offset, length in cells, flat offsets of the cells the move passes through)."""
    moves = []
    for dx in range(-2, 3):
        for dy in range(-2, 3):
            if (dx, dy) == (0, 0) or (abs(dx) == 2 and abs(dy) != 1) or (abs(dy) == 2 and abs(dx) != 1):
                continue
            sx, sy = (dx > 0) - (dx < 0), (dy > 0) - (dy < 0)
            if abs(dx) == 1 and abs(dy) == 1:
                through = [(sx, 0), (0, sy)]
            elif abs(dy) == 2:
                through = [(0, sy), (dx, sy)]
            elif abs(dx) == 2:
                through = [(sx, 0), (sx, dy)]
            else:
                through = []
            moves.append(
                (dy * width + dx, math.hypot(dx, dy), tuple(ty * width + tx for tx, ty in through))
            )
    return moves


def astar_v0(planner: GridPlanner, start: int, goal: int) -> list[int] | None:
    """The cells of the planner's grid from start to goal, as GridPlanner._astar found them."""
    free, width, moves = planner._free, planner._width, _moves_v0(planner._width)
    gy, gx = divmod(goal, width)
    cost = {start: 0.0}
    parent = {start: start}
    closed = bytearray(len(free))
    heap = [(math.hypot(start % width - gx, start // width - gy), 0.0, start)]
    while heap:
        _, g, node = heapq.heappop(heap)
        if closed[node]:
            continue
        if node == goal:
            path = [node]
            while node != start:
                node = parent[node]
                path.append(node)
            return path[::-1]
        closed[node] = 1
        for offset, step, through in moves:
            nxt = node + offset
            if not free[nxt] or closed[nxt]:
                continue
            if through and not all(free[node + t] for t in through):
                continue
            g2 = g + step
            if g2 < cost.get(nxt, math.inf):
                cost[nxt] = g2
                parent[nxt] = node
                ny, nx = divmod(nxt, width)
                heapq.heappush(heap, (g2 + math.hypot(nx - gx, ny - gy), g2, nxt))
    return None
