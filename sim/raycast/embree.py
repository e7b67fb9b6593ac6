"""Embree backend: embreex called directly (float32 at the boundary), two threads (it releases the GIL)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from embreex.mesh_construction import TriangleMesh
from embreex.rtcore_scene import EmbreeScene

from sim.raycast.base import SceneCaster
from sim.raycast.kernels import far_limits
from sim.scene import Scene

Array = np.ndarray

THREADS = 2
MIN_RAYS_PER_THREAD = 20_000  # below this, a second thread costs more than it saves
_POOL = ThreadPoolExecutor(max_workers=THREADS)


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
        if n < 2 * MIN_RAYS_PER_THREAD:  # one call, nothing to join (embree's ids are int32)
            out = self._run(o, d, far)
            return out["geomID"], out["primID"], out["tfar"].astype(np.float64)
        cuts = np.linspace(0, n, THREADS + 1).astype(int)
        futures = [_POOL.submit(self._run, o[a:b], d[a:b], far[a:b]) for a, b in itertools.pairwise(cuts)]
        parts = [f.result() for f in futures]
        geom, prim = (np.concatenate([p[key] for p in parts]) for key in ("geomID", "primID"))
        return geom, prim, np.concatenate([p["tfar"] for p in parts], out=np.empty(n))  # float64, one pass


class EmbreeCaster(SceneCaster):
    def __init__(self, scene: Scene, mode: str = "fast"):
        super().__init__(scene, EmbreeIntersector, mode)
