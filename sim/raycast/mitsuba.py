"""Mitsuba 3 / Dr.Jit backend: the same MeshIntersector face, on LLVM (CPU) or CUDA (GPU) variants.

Mitsuba is imported only when this backend is chosen. The variant (`select_variant`) is the first of
MITSUBA_VARIANTS that loads (cuda_ad_rgb where a GPU and driver exist, else llvm_ad_rgb, which needs a
system libLLVM), or the one named. Rays cross to the device as float32 (3, N) arrays and hits come back to
numpy; the caster's float64 refinement is the same as for Embree. benchmarks/bench_raycast_backends.py
prints rays/s of each against Embree on the same rays.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dogflow.errors import InputError
from sim.raycast.base import SceneCaster
from sim.raycast.kernels import far_limits
from sim.scene import Scene

Array = np.ndarray

MITSUBA_VARIANTS = ("cuda_ad_rgb", "llvm_ad_rgb")  # preference order: the GPU where one works, else the CPU


def select_variant(mi: Any, variant: str | None = None) -> str:
    """Set and return the Mitsuba variant the caster runs on.

    variant None: keep a JIT variant already set (another caster chose it), else the first of
    MITSUBA_VARIANTS that this Mitsuba build lists and that loads (cuda_ad_rgb needs a CUDA device and
    driver; llvm_ad_rgb a system libLLVM). A named variant must be one of MITSUBA_VARIANTS and load.
    """
    if variant is not None and variant not in MITSUBA_VARIANTS:
        raise InputError(f"Mitsuba variant {variant!r} unknown; allowed: {', '.join(MITSUBA_VARIANTS)}")
    current = mi.variant()
    if current in MITSUBA_VARIANTS and variant in (None, current):
        return str(current)
    built = set(mi.variants())
    errors = []
    for name in (variant,) if variant is not None else MITSUBA_VARIANTS:
        if name not in built:
            errors.append(f"{name}: not in this Mitsuba build")
            continue
        try:
            mi.set_variant(name)
            return name
        except Exception as exc:  # a variant without its driver / library raises various types
            errors.append(f"{name}: {exc}")
    raise InputError("no Mitsuba variant could be loaded: " + "; ".join(errors))


def _mitsuba(variant: str | None = None) -> tuple[Any, Any]:
    try:
        import drjit as dr
        import mitsuba as mi
    except ImportError as exc:  # pragma: no cover - mitsuba is a required dependency
        raise InputError(f"the mitsuba backend needs the mitsuba and drjit packages ({exc})") from None
    select_variant(mi, variant)
    return mi, dr


class MitsubaIntersector:
    """One Mitsuba scene of several meshes; geometry index = position in `meshes` (via the shape ids)."""

    def __init__(self, meshes: Sequence[tuple[Array, Array]], variant: str | None = None):
        mi, dr = _mitsuba(variant)
        self.variant = str(mi.variant())
        self._mi, self._dr = mi, dr
        shapes: dict[str, Any] = {"type": "scene"}
        for i, (vertices, faces) in enumerate(meshes):
            mesh = mi.Mesh(
                f"g{i}", len(vertices), len(faces), has_vertex_normals=False, has_vertex_texcoords=False
            )
            params = mi.traverse(mesh)
            params["vertex_positions"] = dr.ravel(
                mi.Point3f(np.ascontiguousarray(vertices.T, dtype=np.float32))
            )
            params["faces"] = dr.ravel(mi.Vector3u(np.ascontiguousarray(faces.T, dtype=np.uint32)))
            params.update()
            shapes[f"g{i}"] = mesh
        self._scene = mi.load_dict(shapes)
        pointer_ids = [int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(s))[0]) for s in self._scene.shapes()]
        self._lookup = np.full(max(pointer_ids, default=0) + 1, -1, dtype=np.int32)
        for s, pid in zip(self._scene.shapes(), pointer_ids, strict=True):
            self._lookup[pid] = int(s.id()[1:])

    def first_hit(self, origins: Array, directions: Array, tfar: Array) -> tuple[Array, Array, Array]:
        n = len(origins)
        if n == 0:
            empty = np.zeros(0, np.int32)
            return empty, empty, np.zeros(0)
        mi, dr = self._mi, self._dr
        o = mi.Point3f(np.ascontiguousarray(origins.T, dtype=np.float32))
        d = mi.Vector3f(np.ascontiguousarray(directions.T, dtype=np.float32))
        far = mi.Float(far_limits(np.ascontiguousarray(tfar, dtype=np.float64)))  # Embree's far limits
        ray = mi.Ray3f(o, d, far, mi.Float(0.0), mi.Color0f())
        si = self._scene.ray_intersect_preliminary(ray)
        t = np.array(si.t, dtype=np.float64)
        hit = np.isfinite(t)
        shape = np.array(dr.reinterpret_array(mi.UInt32, si.shape), dtype=np.int64)
        geom = np.where(hit, self._lookup[np.where(hit, shape, 0)], -1).astype(np.int32)
        prim = np.where(hit, np.array(si.prim_index), -1).astype(np.int32)
        return geom, prim, np.where(hit, t, tfar)


class MitsubaCaster(SceneCaster):
    def __init__(self, scene: Scene, mode: str = "fast", variant: str | None = None):
        super().__init__(scene, lambda meshes: MitsubaIntersector(meshes, variant), mode)
