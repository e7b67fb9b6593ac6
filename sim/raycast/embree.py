"""Embree backend: embreex called directly (float32 at the boundary), on the caster's threads (it releases the
GIL; sim.raycast.threads)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from embreex.mesh_construction import TriangleMesh
from embreex.rtcore_scene import EmbreeScene

from sim.raycast.base import SceneCaster
from sim.raycast.kernels import far_limits
from sim.raycast.threads import MIN_ROWS_PER_THREAD, in_slices, row_cuts
from sim.raycast.threads import THREADS as THREADS  # the benchmarks split their raw casts alike
from sim.scene import Scene

Array = np.ndarray

MIN_RAYS_PER_THREAD = MIN_ROWS_PER_THREAD  # an own-body part's ~40k rays already pay for a second thread


class EmbreeIntersector:
    """One embree scene of several meshes; geometry ids are the meshes' order."""

    def __init__(self, meshes: Sequence[tuple[Array, Array]]):
        self._scene = EmbreeScene()
        for vertices, faces in meshes:
            TriangleMesh(self._scene, vertices.astype(np.float32), faces.astype(np.int32))

    def _run(self, o: Array, d: Array, tfar: Array) -> dict[str, Array]:
        return self._scene.run(o, d, dists=tfar, output=1)

    def first_hit(self, origins: Array, directions: Array, tfar: Array) -> tuple[Array, Array, Array]:
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        # embree reports hits up to tfar; allow for float32 rounding and let the float64 refinement decide
        far = far_limits(np.ascontiguousarray(tfar, dtype=np.float64))
        n = len(o)
        parts = in_slices(lambda a, b: self._run(o[a:b], d[a:b], far[a:b]), row_cuts(n, MIN_RAYS_PER_THREAD))
        if len(parts) == 1:  # one call, nothing to join (embree's ids are int32)
            return parts[0]["geomID"], parts[0]["primID"], parts[0]["tfar"].astype(np.float64)
        geom, prim = (np.concatenate([p[key] for p in parts]) for key in ("geomID", "primID"))
        return geom, prim, np.concatenate([p["tfar"] for p in parts], out=np.empty(n))  # float64, one pass


class EmbreeCaster(SceneCaster):
    def __init__(self, scene: Scene, mode: str = "fast"):
        super().__init__(scene, EmbreeIntersector, mode)
