"""The road in the weather: water film depth, the wet road's darker diffuse return and its mirror, snow cover.

Film: Gallaway's law (sim.weather.surface.SurfaceModel) gives the water film above the texture from the
rain rate. A beam that hits the road hits a flooded patch with probability f = min(WFD / TXD, 1) (one
uniform per road beam, the weather's road stream), else damp texture, else (with the snow-cover
probability) snow.

Diffuse return (Lekner & Dorf 1988): under water the pavement returns
    rho_eff = rho (1 - R)^2 / (n^2 (1 - rho r_int)),  r_int = 1 - (1 - r_ext) / n^2,
R = R(theta) the unpolarised Fresnel reflectance of the film at the beam's incidence on a flooded patch
(grazing beams lose most: R = 0.02 at normal incidence, 0.35 at 80 deg), the diffuse average r_ext on damp
texture. Snow-covered road: rho = snow_road_reflectance.

Mirror (flooded patches): the film reflects the fraction R(theta) of the beam specularly; what the
reflected ray hits returns along the same path, so the sensor sees, at range L = d_road + d_target along
the original beam, the mirror image of the target below the road with
    P / P_threshold = R(theta)^2 rho_t cos(theta_t) T(L) / L^2 / (0.1 / R10^2).
Mirror candidates are `Particles` of kind ROAD_MIRROR (no occlusion), their source the hit object.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dogflow.frame import ClutterKind
from sim.lidar import LidarRays
from sim.raycast.base import RayCaster, RayHits
from sim.rig import LidarSpec
from sim.weather.conditions import Weather
from sim.weather.extinction import extinction
from sim.weather.particles import Particles, detection_threshold, min_candidate_ratio

Array = np.ndarray


def flooded_fraction(weather: Weather) -> float:
    """Fraction of the road under a continuous film: min(WFD / TXD, 1), 0 on a dry road."""
    if not weather.is_wet:
        return 0.0
    return min(weather.film_mm / weather.surface.texture_depth_mm, 1.0)


def fresnel_reflectance(cos_incidence: Array, refractive_index: float) -> Array:
    """(N,) unpolarised Fresnel power reflectance of a flat air / medium interface at incidence cos (N,)."""
    ci = np.clip(np.asarray(cos_incidence, dtype=np.float64), 0.0, 1.0)
    n = refractive_index
    ct = np.sqrt(np.maximum(1.0 - (1.0 - ci**2) / n**2, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        rs = ((ci - n * ct) / (ci + n * ct)) ** 2
        rp = ((n * ci - ct) / (n * ci + ct)) ** 2
    return np.where(ci > 0, 0.5 * (rs + rp), 1.0)


def wet_factor(
    reflectivity: Array, surface_reflectance: Array, refractive_index: float, r_ext: float
) -> Array:
    """(N,) Lekner-Dorf factor rho_eff / rho of a pavement under water: (1 - R)^2 / (n^2 (1 - rho r_int))."""
    n2 = refractive_index**2
    r_int = 1.0 - (1.0 - r_ext) / n2
    return (1.0 - surface_reflectance) ** 2 / (n2 * (1.0 - np.asarray(reflectivity) * r_int))


def road_surface(
    weather: Weather, hits: RayHits, reflectivity: Array, is_ground: Array, rng: np.random.Generator
) -> tuple[Array, Array]:
    """Reflectivity (N,) of the hit surfaces after water and snow, and the flooded mask (N,) of road beams.

    is_ground: (O,) bool per scene object. Draws one uniform per road beam (in ray order) when the road is
    wet or snowy; nothing otherwise.
    """
    n = len(reflectivity)
    flooded = np.zeros(n, bool)
    cover, f = weather.snow_cover, flooded_fraction(weather)
    if not (weather.is_wet or cover > 0):
        return reflectivity, flooded
    road = np.flatnonzero(hits.hit & is_ground[np.maximum(hits.object_index, 0)])
    u = rng.random(len(road))
    out = np.array(reflectivity, dtype=np.float64, copy=True)
    snowy = u < cover  # snow lies on top of any water
    out[road[snowy]] = weather.surface.snow_road_reflectance
    wet = road[~snowy] if weather.is_wet else road[:0]
    film = (u[~snowy] < cover + f * (1.0 - cover)) if weather.is_wet else np.zeros(0, bool)
    flooded[wet[film]] = True
    s = weather.surface
    index = weather.model.water_refractive_index
    r_surface = np.where(
        film, fresnel_reflectance(hits.cos_incidence[wet], index), s.diffuse_water_reflectance
    )
    out[wet] = out[wet] * wet_factor(out[wet], r_surface, index, s.diffuse_water_reflectance)
    return out, flooded


def mirror_candidates(
    spec: LidarSpec,
    weather: Weather,
    rays: LidarRays,
    hits: RayHits,
    flooded: Array,
    caster: RayCaster,
    reflectivity_of_hits: Callable[[RayHits], Array],
    is_ground: Array,
) -> Particles:
    """Road-mirror returns of the flooded road beams (module docstring) as ROAD_MIRROR candidates.

    reflectivity_of_hits: the material reflectivity (M,) of hits of the reflected rays.
    """
    rows = np.flatnonzero(flooded)
    empty = Particles.concatenate([])
    if len(rows) == 0:
        return empty
    d, normal = rays.directions[rows], hits.normal[rows]
    d1 = hits.distance_m[rows]
    point = rays.origins_m[rows] + d1[:, None] * d
    reflected = d - 2.0 * np.einsum("ij,ij->i", d, normal)[:, None] * normal
    second = caster.cast(point + 1e-4 * normal, reflected, rays.times_s[rows], spec.max_range_m - d1)
    ok = second.hit & ~is_ground[np.maximum(second.object_index, 0)]
    if not ok.any():
        return empty
    rows, d1, second_rows = rows[ok], d1[ok], np.flatnonzero(ok)
    target = _subset_hits(second, second_rows)
    total = d1 + target.distance_m
    mirror = fresnel_reflectance(hits.cos_incidence[rows], weather.model.water_refractive_index)
    alpha = extinction(weather).total_per_m
    intensity = mirror**2 * reflectivity_of_hits(target) * target.cos_incidence * np.exp(-2.0 * alpha * total)
    power = intensity / total**2 / detection_threshold(spec)
    keep = (power >= min_candidate_ratio(spec, weather.model)) & (total <= spec.max_range_m)
    m = int(keep.sum())
    return Particles(
        rows[keep].astype(np.int64),
        total[keep],
        np.zeros(m),
        power[keep],
        intensity[keep],
        np.full(m, int(ClutterKind.ROAD_MIRROR), np.uint8),
        target.object_index[keep].astype(np.int32),
    )


def _subset_hits(hits: RayHits, rows: Array) -> RayHits:
    return RayHits(
        hits.distance_m[rows],
        hits.object_index[rows],
        hits.triangle_index[rows],
        hits.normal[rows],
        hits.cos_incidence[rows],
    )
