"""Frozen oracle: `footprint_clearance` as it was before it skipped the segments its bound rules out.

Every pose against every segment, in blocks; kept only so that the tests can
check that the pruned version gives the same numbers, bit for bit.
"""

from __future__ import annotations

import numpy as np

from wheelchaird.evaluate.geometry import (
    Box,
    Scene,
    _point_box_distance,
    _to_body,
    points_in_polygon,
    segment_segment_distance,
)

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
