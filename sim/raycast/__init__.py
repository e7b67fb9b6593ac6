"""Ray casting against a Scene at per-ray times: one small interface, several backends.

    caster = make_caster(scene)                  # embree (default), "mitsuba", or "trimesh" (exact, slow)
    hits = caster.cast(origins_m, directions, times_s, max_range_m)

Rays are world-frame (N, 3) float64 origins and unit directions, each with its own time (N,) in seconds,
so motion distortion is exact: every actor is where its analytic motion puts it at that ray's time.
"""

from __future__ import annotations

from dogflow.errors import InputError
from sim.raycast.base import RayCaster, RayHits
from sim.scene import Scene

BACKENDS = ("embree", "mitsuba", "trimesh")


def make_caster(scene: Scene, backend: str = "embree") -> RayCaster:
    """A caster for `scene`; the backend's dependency is imported only when it is chosen."""
    if backend == "embree":
        from sim.raycast.embree import EmbreeCaster

        return EmbreeCaster(scene)
    if backend == "mitsuba":
        from sim.raycast.mitsuba import MitsubaCaster

        return MitsubaCaster(scene)
    if backend == "trimesh":
        from sim.raycast.reference import TrimeshCaster

        return TrimeshCaster(scene)
    raise InputError(f"ray-casting backend {backend!r} unknown; allowed: {', '.join(BACKENDS)}")


__all__ = ["BACKENDS", "RayCaster", "RayHits", "make_caster"]
