"""Conservative culling helpers: the reference mode's cone test, the azimuth order of rays in no useful
order, the own body's leaf boxes.

An actor seen from outside its sphere subtends a cone of half-angle theta around the axis from the rays'
origins to it; the reference mode tests every ray's direction against it (`cone_test`), a superset of the
rays that can reach the actor; the float64 sphere test at each ray's time and the cast decide. The fast
mode culls chunks of consecutive rays instead (sim.raycast.kernels.ray_chunks / chunk_pairs), which
needs rays in an order that keeps a chunk's directions together (a lidar's firing order); rays in no such
order are chunked in the order of their azimuth bucket (`DirectionBins`).
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray

AZIMUTH_BINS = 720  # 0.5 deg buckets: a chunk of 64 rays spans one
COS_MARGIN = 1e-6  # float32 rounding of the cone test's dot product


class DirectionBins:
    """Rays (N,) bucketed by the azimuth of their directions (N, 3): `order` (N,) the rows by bucket."""

    def __init__(self, d32: Array):
        azimuth = np.arctan2(d32[:, 1], d32[:, 0]).astype(np.float64)
        scale = AZIMUTH_BINS / (2.0 * np.pi)
        bins = np.clip(((azimuth + np.pi) * scale).astype(np.int64), 0, AZIMUTH_BINS - 1).astype(np.int16)
        self.order = np.argsort(bins, kind="stable")  # radix sort on int16: O(N)


def cone_test(d32: Array, rows: Array, axis: Array, cos_half: float) -> Array:
    """(M,) bool: directions d32[rows] within the cone (float32 dot product, the exhaustive test's rule)."""
    cosines = np.take(d32, rows, axis=0) @ axis.astype(np.float32)
    return cosines >= np.float32(cos_half - COS_MARGIN)


def leaf_boxes(vertices: Array, faces: Array, leaf_triangles: int = 8) -> Array:
    """Boxes (L, 2, 3) (min, max corners) that together hold every triangle of a mesh (vertices (V, 3),
    faces (F, 3)): the triangles split at the median centroid along the longest axis until at most
    leaf_triangles remain, each leaf boxed. A ray that meets no box cannot meet the mesh."""
    if len(faces) == 0:
        return np.empty((0, 2, 3))
    tri = vertices[faces]
    lo, hi, centroid = tri.min(1), tri.max(1), tri.mean(1)
    boxes = []
    stack = [np.arange(len(faces))]
    while stack:
        rows = stack.pop()
        if len(rows) <= leaf_triangles:
            boxes.append([lo[rows].min(0), hi[rows].max(0)])
            continue
        c = centroid[rows]
        axis = int(np.argmax(c.max(0) - c.min(0)))
        order = rows[np.argsort(c[:, axis], kind="stable")]
        half = len(order) // 2
        stack += [order[:half], order[half:]]
    return np.array(boxes, dtype=np.float64).reshape(-1, 2, 3)
