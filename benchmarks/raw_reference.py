"""The benchmarks' raw reference: every object placed at one time in one pre-built Embree scene, and the bare
geometry-id cast of the simulator's rays against it, split over threads as sim.raycast.embree splits them."""

from __future__ import annotations

import itertools
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from embreex.mesh_construction import TriangleMesh
from embreex.rtcore_scene import EmbreeScene

from sim.raycast.embree import MIN_RAYS_PER_THREAD, THREADS
from sim.scene import Scene


def raw_scene(scene: Scene, t: float) -> EmbreeScene:
    """Every object of `scene` placed at time t, in one Embree scene (float32, as the simulator uses)."""
    out = EmbreeScene()
    for obj in scene.objects:
        v = obj.asset.vertices_m
        if obj.motion is not None:
            v = obj.motion.to_world(v, np.full(len(v), t))
        TriangleMesh(out, v.astype(np.float32), obj.asset.faces.astype(np.int32))
    return out


def raw_cast(
    scene: EmbreeScene, o: np.ndarray, d: np.ndarray, far: np.ndarray, pool: ThreadPoolExecutor
) -> None:
    """Geometry-id cast on the simulator's thread count (EmbreeIntersector's rule)."""
    threads = THREADS if len(o) >= 2 * MIN_RAYS_PER_THREAD else 1
    cuts = np.linspace(0, len(o), threads + 1).astype(int)
    futures = [
        pool.submit(scene.run, o[a:b], d[a:b], far[a:b], "INTERSECT", 1) for a, b in itertools.pairwise(cuts)
    ]
    for f in futures:
        f.result()
