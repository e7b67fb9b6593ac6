"""Tire spray and lifted snow behind vehicles: a plume per wheel track, on the lidar beams as a soft target.

Plume of one wheel track of a vehicle moving at speed v (body frame: x forward, the plume behind the
rear x_r), for particles of diameter D, fall speed v_t and density rho_p (sim.weather.surface):
  - source: the airborne mass per metre of road, m' (kg/m). Spray: f(v) w (WFD + TXD) rho_w with w the
    track width, WFD + TXD the water on and in the road texture, f(v) = f_ref v / v_ref the airborne share.
    Snow: snow_lift_we_mm w rho_w v / v_ref times the road's snow cover.
  - the near wake mixes it up to the height H (the vehicle's height); the cloud's top then settles at v_t,
    top(s) = H (1 - s / T) at age s = (x_r - x) / v, so the plume lives T = H / v_t and is L = v T long
    (length proportional to speed, a wedge from H at the rear to the road at L);
  - lateral spread by wake turbulence: sigma_y(s)^2 = sigma_0^2 + 2 K s about the track's y.
  Mean mass concentration c(x, y, z) = (m' / H) N(y; y_track, sigma_y(s)) for 0 <= z <= top(s), 0 <= s <= T.
Extinction alpha = c 3 / (rho_p D) (Q_ext = 2), backscatter beta = alpha / S (S the lidar ratio).

On the beams (`plume_returns`), Monte Carlo droplets: the plume is a cloud of droplets of diameter D whose
number density is c / (rho_p pi D^3 / 6); a droplet at range r intercepts f = (D / D_beam(r))^2 of the beam
(as the rain drops of sim.weather.particles) and removes Q f of it. A beam's crossing of the wedge is cut
into cells; the expected optical depth of a cell, tau = integral alpha dl, is computed analytically
(`segment_depth`). Single droplets (f ~ 1e-5) are never detectable one by one: what a beam sees is the
cloud's soft-target echo (Hahner et al. 2021, sim.weather.fog), the pulse convolved with the backscatter
profile along the beam, reported at the range of the maximum received power, with the near-field
coupling eta of every atmospheric return. It comes from the echo cell, one pulse length of the crossing
placed where that power peaks (`echo_cell`: on the cloud around the beam's closest approach to a track,
not at the wedge's edge, metres in front of it), behind the transmission of the plume in front of it.
The droplets of an echo cell are drawn in ECHO_PARTS equal parts (Poisson counts with the means
tau_j / (Q f)) wherever their echo can reach the detection floor, and its echo is the soft-target integral
over the drawn profile (`profile_echo`); the rest of a beam's droplets, in all plumes, only
dim its hard target, and are drawn as one Poisson count per beam with the same mean and variance as the
cell-by-cell counts (`plume_returns`). The hard target behind loses exp(-2 x) with x the drawn depth. A
thick cloud reaches an intensity of pi / (2 S) = 0.024 for spray: above DoGFlow's 0.008, as on real
sensors. The droplets are drawn per frame (lidar stream 3), so spray returns do not persist point by
point between frames.

Two bounded cuts, each below the truncation of the tracks' 5 sigma band (< e^-12 of the mass): a cell
entirely beyond TRACK_TAIL_SIGMAS of a track gets none of its depth, and an echo cell is not drawn where
the Chernoff bound of its count reaching the floor is below ECHO_SKIP_PROBABILITY (1e-9 per cell; its
depth still dims the hard target: it joins the beam's moment-matched Poisson draw of the other droplets).

The per-beam geometry (crossings, cells, depths, and their sums per beam over all plumes) runs in one
pass of the numba kernel spray_kernel.sweep_plumes, which repeats the float operations of `_sweep_numpy`
(per plume `_crossings_numpy`, then bincount) in the same order (bit-identical); the numpy functions
here are its reference (`compiled=False`, or USE_COMPILED = False). The kernel takes four shortcuts that
change no result: it culls a beam whose horizontal path cannot reach a plume's bounding box, skips the
cells of a crossing that stays beyond TRACK_TAIL_SIGMAS of every track (each of them would get 0.0),
decides an echo cell without its log where a log-free bound already decides it (`_drawn`), and drops a
candidate echo cell once a bound of its score cannot beat the best (or its start equals the entry or the
best's). The
draws are numpy's in both, from the same Generator in the same order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.lidar import LidarRays
from sim.motion import PosesAt, time_groups
from sim.rig import LidarSpec
from sim.scene import Scene
from sim.weather import spray_kernel
from sim.weather.conditions import Weather
from sim.weather.model import WeatherModel
from sim.weather.particles import (
    Particles,
    beam_diameter_m,
    detection_threshold,
    min_candidate_ratio,
    overlap,
)
from sim.weather.surface import HEAVY_VEHICLES, LIGHT_VEHICLES, PlumeSpecies

Array = np.ndarray

USE_COMPILED = True  # plume_returns' default path: the numba kernels (sim.weather.spray_kernel), else numpy
QUADRATURE_SPLITS = 3  # cells (uniform in sigma_y) of a hard-target beam's path through a wedge
BLOCK_ROWS = 8192  # rows per block of the cell integrals
EXTINCTION_EFFICIENCY = 2.0  # Q_ext of a droplet, as PlumeSpecies.extinction_per_kg
TRACK_TAIL_SIGMAS = 5.0  # a cell entirely beyond this many sigma_y of a track gets none of its depth
ECHO_SKIP_PROBABILITY = 1e-9  # an echo cell is not drawn if its echo reaches the floor less often than this
ECHO_PARTS = 6  # parts of an echo cell (c tau_H / 6 = 1 m): its profile, on which its echo is integrated
ECHO_DENSITY_CAP = 0.4  # >= phi(0) = 0.39894 (with the table CDF's slope): the echo cells' depth bound


@dataclass(frozen=True)
class TrackPlume:
    """The mean plume of one wheel track (module docstring), body frame of its vehicle.

    rear_x_m: x_r. track_y_m: y of the track. height_m: H. speed_mps: v. mass_per_m_kg: m'.
    """

    species: PlumeSpecies
    rear_x_m: float
    track_y_m: float
    height_m: float
    speed_mps: float
    mass_per_m_kg: float
    sigma0_m: float
    diffusivity_m2_s: float

    @property
    def lifetime_s(self) -> float:
        return self.height_m / self.species.fall_speed_mps

    @property
    def length_m(self) -> float:
        return self.speed_mps * self.lifetime_s

    def sigma_y_m(self, age_s: Array) -> Array:
        return np.sqrt(self.sigma0_m**2 + 2.0 * self.diffusivity_m2_s * np.asarray(age_s))

    def top_m(self, age_s: Array) -> Array:
        return self.height_m * np.clip(1.0 - np.asarray(age_s) / self.lifetime_s, 0.0, 1.0)

    def mean_concentration(self, body_m: Array) -> Array:
        """(N,) mean particle mass concentration (kg/m^3) at body-frame points (N, 3)."""
        p = np.asarray(body_m, dtype=np.float64)
        age = (self.rear_x_m - p[:, 0]) / self.speed_mps
        inside = (age >= 0) & (age <= self.lifetime_s) & (p[:, 2] >= 0) & (p[:, 2] <= self.top_m(age))
        sy = self.sigma_y_m(np.clip(age, 0.0, None))
        lateral = np.exp(-0.5 * ((p[:, 1] - self.track_y_m) / sy) ** 2) / (math.sqrt(2 * math.pi) * sy)
        return np.where(inside, self.mass_per_m_kg / self.height_m * lateral, 0.0)


def track_plumes(scene: Scene, weather: Weather, time_s: float) -> list[tuple[int, TrackPlume]]:
    """(object index, TrackPlume) of every wheel track of every vehicle fast enough to spray or lift snow."""
    s = weather.surface
    wet = weather.is_wet and s.spray_fraction > 0
    cover = weather.snow_cover
    if not weather.spray or not (wet or (cover > 0 and s.snow_lift_we_mm > 0)):
        return []
    water_mm = weather.film_mm + s.texture_depth_mm  # on and in the texture
    out = []
    for index, obj in enumerate(scene.objects):
        heavy = obj.category in HEAVY_VEHICLES
        if obj.motion is None or not (heavy or obj.category in LIGHT_VEHICLES):
            continue
        speed = float(np.linalg.norm(obj.motion.velocity_mps(np.array([time_s]))[0]))
        if speed < max(s.min_spray_speed_mps, 1e-3):
            continue
        lo, hi = obj.asset.vertices_m.min(axis=0), obj.asset.vertices_m.max(axis=0)
        width = s.heavy_track_width_m if heavy else s.light_track_width_m
        share = speed / s.spray_reference_speed_mps
        sources = []
        if wet:  # kg of airborne water per metre of road and track
            sources.append((s.spray, s.spray_fraction * share * width * water_mm * 1e-3 * 1000.0))
        if cover > 0 and s.snow_lift_we_mm > 0:
            sources.append((s.snow, cover * share * width * s.snow_lift_we_mm * 1e-3 * 1000.0))
        centre_y, half = 0.5 * (lo[1] + hi[1]), 0.5 * (hi[1] - lo[1]) - 0.5 * width
        for species, mass in sources:
            for y in (centre_y - half, centre_y + half):
                plume = TrackPlume(
                    species,
                    float(lo[0]),
                    float(y),
                    float(hi[2]) * s.wake_height_factor,
                    speed,
                    mass,
                    s.lateral_sigma_m,
                    s.eddy_diffusivity_m2_s,
                )
                out.append((index, plume))
    return out


def plumes_by_source(tracks: list[tuple[int, TrackPlume]]) -> tuple[list[list[TrackPlume]], list[int]]:
    """The tracks (vehicle index, plume track) grouped into one plume per vehicle and species, in
    (vehicle, species kind) order, and each plume's source vehicle."""
    keys = sorted({(i, p.species.kind) for i, p in tracks})
    plumes = [[p for i, p in tracks if (i, p.species.kind) == key] for key in keys]
    return plumes, [i for i, _ in keys]


def plume_returns(
    spec: LidarSpec,
    weather: Weather,
    tracks: list[tuple[int, TrackPlume]],
    scene: Scene,
    rays: LidarRays,
    limit_m: Array,
    alpha_per_m: float,
    rng: np.random.Generator,
    compiled: bool | None = None,
) -> Particles:
    """Monte Carlo droplets of the plumes on every beam in front of its hard target (limit_m (N,)).

    Per vehicle and species (a plume: its tracks share rear, height, speed), the beam crossings
    (`Crossings`, summed per beam into `SprayOnBeams` by `_sweep_numpy` or the compiled
    spray_kernel.sweep_plumes): the part [t0, t1] of a beam inside
    the wedge (and the tracks' 5 sigma band) is exact (`wedge_interval`); a beam entering within
    spray_echo_range_m gets an echo cell of one pulse length where its echo peaks (`echo_cell`), and a
    beam with a hard target the rest of its crossing in cells: one in front of the echo cell, the rest
    behind it uniform in sigma_y (QUADRATURE_SPLITS cells without an echo cell). Draws, from rng in this
    order:
      1. the droplet counts of the ECHO_PARTS parts of every echo cell whose echo can reach the detection
         floor (`_echo_drawn`), Poisson with the means tau_j / (Q f); its echo is the soft-target echo of
         the drawn profile behind the expected transmission of the plume in front (`profile_echo`);
      2. per hard-target beam, one Poisson count for the rest of its droplets in all plumes (the cells
         in front of and behind the echo cells, and echo cells not drawn): with L the sum of their
         expected depths and V the sum of Q f tau over them, N ~ Poisson(L^2 / V) droplets of depth V / L
         each, so the drawn depth has the mean L and the variance V of independent cell-by-cell counts.
    The hard target loses exp(-2 (drawn echo cells + rest)): one depth-only particle per beam, at its
    nearest plume entry. compiled (default USE_COMPILED): the crossings and sums by the numba kernel,
    bit-identical to the numpy reference (False); the draws are the same.
    """
    compiled = USE_COMPILED if compiled is None else compiled
    model = weather.model
    if not tracks or len(rays) == 0:
        return Particles.concatenate([])
    thr = detection_threshold(spec)
    floor = min_candidate_ratio(spec, model)
    plumes, sources = plumes_by_source(tracks)
    on = (_sweep_compiled if compiled else _sweep_numpy)(spec, weather, plumes, scene, sources, rays, limit_m)
    if not (on.hard.any() or len(on.echo_rows)):
        return Particles.concatenate([])
    counts = rng.poisson(on.echo_parts / on.echo_q[:, None])  # the echo cells' parts, plume by plume
    drawn_parts = counts * on.echo_q[:, None]
    drawn = drawn_parts.sum(axis=1)
    hard = np.isfinite(limit_m)[on.echo_rows]
    depth = np.bincount(on.echo_rows, weights=np.where(hard, drawn, 0.0), minlength=len(rays))
    parts: list[Particles] = []
    bounds = np.concatenate([[0], np.cumsum(on.echo_counts)])
    for index, plume, lo, hi in zip(sources, plumes, bounds[:-1], bounds[1:], strict=True):
        if hi == lo:
            continue
        species, echoed = plume[0].species, slice(lo, hi)
        # the echoes of the drawn cells
        # the echo is at most eta (pi / S) sum_j x_j / e_j^2 (e_j a part's near edge; K, xi, T <= 1 and
        # (1 - e^(-2x)) / 2 <= x): only cells whose bound reaches the floor are integrated
        edges = part_edges(on.echo_start_m[echoed], on.echo_end_m[echoed], on.echo_parts.shape[1])
        bound = (drawn_parts[echoed] / (edges[:, :-1] * edges[:, :-1])).sum(axis=1)
        loud = np.flatnonzero(bound >= floor_depth_of(spec, model, species))
        edges, loud = edges[loud], lo + loud
        power, range_m = profile_echo(
            model, species, edges, drawn_parts[loud], on.echo_front_depth[loud], alpha_per_m, compiled
        )
        power *= model.near_field_coupling / thr
        ok = np.flatnonzero(power >= floor)
        intensity = power[ok] * range_m[ok] ** 2 * thr / model.near_field_coupling
        z = np.zeros(len(ok))
        rows = on.echo_rows[loud[ok]]
        parts.append(_particles(rows, range_m[ok], z, power[ok], intensity, species.kind, index))
    beams = np.flatnonzero(on.hard)
    drawn_rest = np.zeros(len(beams))
    some = np.flatnonzero(on.rest_var[beams] > 0)
    m, v = on.rest_depth[beams[some]], on.rest_var[beams[some]]
    drawn_rest[some] = rng.poisson(m * m / v) * (v / m)
    z = np.zeros(len(beams))
    parts.insert(0, _particles(beams, on.entry_m[beams], depth[beams] + drawn_rest, z, z, 0, -1))
    return Particles.concatenate(parts)


@dataclass(frozen=True, eq=False)
class SprayOnBeams:
    """What the P plumes of a sweep leave on its B beams, for `plume_returns`' draws.

    Per beam (B,): rest_depth L and rest_var V, the sums over the beam's hard-target crossings of the
    expected depth of the droplets not in a drawn echo cell and of Q f tau over them; entry_m, the
    nearest entry of such a crossing (inf: none); hard, whether it has one. The E drawn echo cells,
    plume by plume (each plume's in beam order): echo_rows (E,) their beams, echo_start_m, echo_end_m,
    echo_depth (expected one-way depth), echo_q (Q f of their droplets), echo_front_depth (the expected
    depth between the beam's entry into the plume and the cell), echo_parts (E, ECHO_PARTS) its expected
    depth in equal parts; echo_counts (P,) per plume."""

    rest_depth: Array
    rest_var: Array
    entry_m: Array
    hard: Array
    echo_rows: Array
    echo_start_m: Array
    echo_end_m: Array
    echo_depth: Array
    echo_q: Array
    echo_front_depth: Array
    echo_parts: Array
    echo_counts: Array


@dataclass(frozen=True, eq=False)
class SweepSetup:
    """What both sweep paths share for the P plumes on a sweep's B beams: columns (6, B) the world beams
    (x, y, z, dx, dy, dz), group (B,) their time group of group_times_s (G,), reach_m (B,) where each
    ends (its hard target, else max range), finite (B,) whether at a hard target, poses (P) each plume's
    vehicle at the group times, floor_depths (P) `floor_depth_of` its species."""

    columns: Array
    group: Array
    group_times_s: Array
    reach_m: Array
    finite: Array
    poses: list[PosesAt]
    floor_depths: list[float]

    @staticmethod
    def of(
        spec: LidarSpec,
        model: WeatherModel,
        plumes: list[list[TrackPlume]],
        scene: Scene,
        sources: list[int],
        rays: LidarRays,
        limit_m: Array,
    ) -> SweepSetup:
        times, group = time_groups(rays.times_s)
        poses = []
        for index in sources:
            motion = scene.objects[index].motion
            assert motion is not None
            poses.append(PosesAt.of(motion, times))
        columns = np.empty((6, len(rays)))  # written once, not concatenated and then copied
        columns[:3], columns[3:] = rays.origins_m.T, rays.directions.T
        return SweepSetup(
            columns,
            group,
            times,
            np.minimum(limit_m, spec.max_range_m),  # a beam without a hard target ends at max range
            np.isfinite(limit_m),
            poses,
            [floor_depth_of(spec, model, plume[0].species) for plume in plumes],
        )


def _sweep_numpy(
    spec: LidarSpec,
    weather: Weather,
    plumes: list[list[TrackPlume]],
    scene: Scene,
    sources: list[int],
    rays: LidarRays,
    limit_m: Array,
) -> SprayOnBeams:
    """`SprayOnBeams` from each plume's `Crossings` (`_crossings_numpy`), summed per beam by bincount in
    the plumes' order: the reference of spray_kernel.sweep_plumes."""
    model, n = weather.model, len(rays)
    on = SweepSetup.of(spec, model, plumes, scene, sources, rays, limit_m)
    finite, echo_m = on.finite, weather.surface.spray_echo_range_m
    found = [
        _crossings_numpy(spec, model, plume, on.columns, poses, on.group, on.reach_m, finite, echo_m, floor)
        for plume, poses, floor in zip(plumes, on.poses, on.floor_depths, strict=True)
    ]
    rest_rows, rest, rest_var = [], [], []
    for c in found:
        hard = finite[c.rows]
        undrawn = np.where(c.echo, 0.0, c.cell_depth)[hard]  # an echo cell not drawn joins the rest
        rest_rows.append(c.rows[hard])
        rest.append(c.depth[hard] + undrawn)
        rest_var.append(c.depth_var[hard] + c.cell_q[hard] * undrawn)
    hard_rows = np.concatenate(rest_rows)
    entry = np.full(n, np.inf)
    np.minimum.at(entry, hard_rows, np.concatenate([c.entry_m[finite[c.rows]] for c in found]))
    return SprayOnBeams(
        np.bincount(hard_rows, weights=np.concatenate(rest), minlength=n),
        np.bincount(hard_rows, weights=np.concatenate(rest_var), minlength=n),
        entry,
        np.bincount(hard_rows, minlength=n) > 0,
        np.concatenate([c.rows[c.echo] for c in found]),
        np.concatenate([c.cell_start_m[c.echo] for c in found]),
        np.concatenate([c.cell_end_m[c.echo] for c in found]),
        np.concatenate([c.cell_depth[c.echo] for c in found]),
        np.concatenate([c.cell_q[c.echo] for c in found]),
        np.concatenate([c.front_depth[c.echo] for c in found]),
        np.concatenate([c.parts[c.echo] for c in found]),
        np.array([np.count_nonzero(c.echo) for c in found], np.int64),
    )


def floor_depth_of(spec: LidarSpec, model: WeatherModel, species: PlumeSpecies) -> float:
    """x_min / t0^2: a cell's echo is at most eta (pi / S) x / t0^2 (units of P_threshold), so it can reach
    the detection floor only if its drawn depth x is at least this times t0^2."""
    return (
        min_candidate_ratio(spec, model)
        * detection_threshold(spec)
        * species.lidar_ratio_sr
        / (model.near_field_coupling * math.pi)
    )


@dataclass(frozen=True, eq=False)
class Crossings:
    """R beam crossings of one vehicle's plume (one species): rows (R,) the beams; entry_m (R,) t0;
    cell_start_m, cell_end_m, front_depth, cell_depth, cell_q (R,): the echo cell [start, end]
    (`echo_cell`), the expected one-way optical depth in front of it and its own, and its droplets' Q f
    (beams whose echo cell is placed, else t0, t0, 0, 0, 0); echo (R,): whether the echo cell's droplets
    are drawn (`_echo_drawn`); parts (R, ECHO_PARTS): a drawn echo cell's expected depth in equal parts
    (`part_edges`; else 0); depth, depth_var (R,): the expected depth of the rest of the crossing (in
    front of and behind the echo cell, or all of it) and the sum of Q f tau over its cells (beams with a
    hard target, else 0). A crossing is kept where its beam has a hard target or its echo is drawn."""

    rows: Array
    entry_m: Array
    depth: Array
    depth_var: Array
    cell_start_m: Array
    cell_end_m: Array
    front_depth: Array
    cell_depth: Array
    cell_q: Array
    echo: Array
    parts: Array


def _echo_drawn(cell_depth: Array, cell_q: Array, entry_m: Array, floor_depth: float) -> Array:
    """Whether an echo cell's droplets are drawn: unless the Chernoff bound of the Poisson count N (mean
    lam = tau_c / (Q f)) reaching the n = floor_depth t0^2 / (Q f) droplets whose echo would reach the
    floor, P(N >= n) <= exp(n - lam - n ln(n / lam)) for n > lam, is below ECHO_SKIP_PROBABILITY."""
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = cell_depth / cell_q
        n = floor_depth * entry_m**2 / cell_q
        bound = n - lam - n * np.log(n / lam)
    return (lam > 0) & ((n <= lam) | (bound >= math.log(ECHO_SKIP_PROBABILITY)))


def _depth_scale(p: TrackPlume) -> float:
    """extinction_per_kg m' / H: alpha per unit lateral density phi (1/m) of a track."""
    return p.species.extinction_per_kg() * p.mass_per_m_kg / p.height_m


def _echo_cap(plume: list[TrackPlume]) -> float:
    """The factor of an upper bound of an echo cell's depth (`_segment_depth`): kappa <= sqrt 2 (sigma_m^2
    is the mean of the ends' sigma^2), and per track the integral of phi over the cell is at most
    ECHO_DENSITY_CAP dt / sigma_0 (phi <= phi(0) / sigma_y) and at most 1 / |d_y| (all of the track's
    lateral mass). Returns scale sqrt(2) x (the number of tracks); the caller multiplies it by
    min(ECHO_DENSITY_CAP dt / sigma_0, 1 / |d_y|)."""
    return _depth_scale(plume[0]) * math.sqrt(2.0) * len(plume)


def _scalars(model: WeatherModel, plume: list[TrackPlume], echo_m: float, floor_depth: float) -> Array:
    p = plume[0]
    return np.array(
        [
            _depth_scale(p),
            model.overlap_start_m,
            echo_m,
            model.pulse_length_m,
            floor_depth,
            math.log(ECHO_SKIP_PROBABILITY),
            TRACK_TAIL_SIGMAS,
            QUADRATURE_SPLITS,
            _echo_cap(plume),
            ECHO_DENSITY_CAP / p.sigma0_m,
            ECHO_PARTS,
        ]
    )


def _sweep_compiled(
    spec: LidarSpec,
    weather: Weather,
    plumes: list[list[TrackPlume]],
    scene: Scene,
    sources: list[int],
    rays: LidarRays,
    limit_m: Array,
) -> SprayOnBeams:
    """`SprayOnBeams` by spray_kernel.sweep_plumes: every beam against every plume in one pass."""
    rest, rest_var, entry, hard, rows, cells, counts = spray_kernel.sweep_plumes(
        *_kernel_arguments(spec, weather, plumes, scene, sources, rays, limit_m)
    )
    start_m, end_m, depth, q, front = (np.ascontiguousarray(c) for c in cells[:, :5].T)
    parts = np.ascontiguousarray(cells[:, 5:])
    return SprayOnBeams(
        rest, rest_var, entry, hard, rows[:, 1].copy(), start_m, end_m, depth, q, front, parts, counts
    )


def _kernel_arguments(
    spec: LidarSpec,
    weather: Weather,
    plumes: list[list[TrackPlume]],
    scene: Scene,
    sources: list[int],
    rays: LidarRays,
    limit_m: Array,
) -> tuple[Array, ...]:
    """The arguments of spray_kernel.sweep_plumes (its docstring) for the plumes on a sweep's beams."""
    model = weather.model
    on = SweepSetup.of(spec, model, plumes, scene, sources, rays, limit_m)
    poses = np.empty((len(on.group_times_s), len(plumes), 5))
    for k, at in enumerate(on.poses):
        poses[:, k, 0], poses[:, k, 1], poses[:, k, 2:] = at.cos, at.sin, at.centre
    tracks = np.zeros((len(plumes), max(len(plume) for plume in plumes)))
    for k, plume in enumerate(plumes):
        tracks[k, : len(plume)] = [q.track_y_m for q in plume]
    echo_m = weather.surface.spray_echo_range_m
    return (
        on.columns,
        on.group,
        on.reach_m,
        on.finite,
        poses,
        np.array([_wedge_constants(plume) for plume in plumes]),
        np.array([_spread_constants(plume[0]) for plume in plumes]),
        tracks,
        np.array([len(plume) for plume in plumes], np.int64),
        np.array([_beam_constants(spec, plume[0]) for plume in plumes]),
        np.array(
            [_scalars(model, plume, echo_m, f) for plume, f in zip(plumes, on.floor_depths, strict=True)]
        ),
    )


def _beam_constants(spec: LidarSpec, p: TrackPlume) -> tuple[float, float, float, float]:
    """aperture (m), divergence (mrad), droplet diameter (m) and Q of the kernel's `_droplet_q`."""
    return spec.aperture_m, spec.beam_divergence_mrad, p.species.diameter_mm * 1e-3, EXTINCTION_EFFICIENCY


def _crossings_numpy(
    spec: LidarSpec,
    model: WeatherModel,
    plume: list[TrackPlume],
    columns: Array,
    poses: PosesAt,
    group: Array,
    reach_m: Array,
    finite: Array,
    echo_m: float,
    floor_depth: float,
) -> Crossings:
    """`Crossings` of one plume in whole-array numpy steps: the per-plume step of `_sweep_numpy`, the
    reference of spray_kernel.sweep_plumes."""
    body = BodyRays(*columns).to_body(poses, group)
    t0, t1 = wedge_interval(plume, body, model.overlap_start_m, reach_m)
    rows = np.flatnonzero(t1 > t0)
    rows = rows[finite[rows] | (t0[rows] < echo_m)]  # a sky beam can only echo
    on, a, b = body.take(rows), t0[rows], t1[rows]
    n = len(rows)
    cell_start, cell_end, front = a.copy(), a.copy(), np.zeros(n)
    cell_depth, cell_q = np.zeros(n), np.zeros(n)
    near = np.flatnonzero(a < echo_m)
    end = np.minimum(b[near], a[near] + model.pulse_length_m)
    q = droplet_q(spec, plume[0].species, 0.5 * (end + a[near]))
    with np.errstate(divide="ignore"):
        cap = _echo_cap(plume) * np.minimum(
            ECHO_DENSITY_CAP / plume[0].sigma0_m * (end - a[near]), 1.0 / np.abs(on.dy[near])
        )
    # the depth bound of any cell of one pulse length in the crossing (the entry cell's Q f and range are
    # the largest): where even it cannot reach the floor, no echo cell is placed
    probed = near[_echo_drawn(cap, q, a[near], floor_depth)]
    start, stop, ahead, depth = echo_cell(
        plume, on.take(probed), a[probed], b[probed], model.pulse_length_m, echo_m
    )
    cell_start[probed], cell_end[probed], front[probed], cell_depth[probed] = start, stop, ahead, depth
    cell_q[probed] = droplet_q(spec, plume[0].species, 0.5 * (stop + start))
    echo = np.zeros(n, bool)
    echo[probed] = _echo_drawn(cell_depth[probed], cell_q[probed], start, floor_depth)
    parts = np.zeros((n, ECHO_PARTS))
    drawn = np.flatnonzero(echo)
    parts[drawn] = segment_depth(
        plume, on.take(drawn), part_edges(cell_start[drawn], cell_end[drawn], ECHO_PARTS)
    )
    depth, depth_var = np.zeros(n), np.zeros(n)
    behind = cell_q > 0  # the rest of the crossing: in front of and behind a probed echo cell, else all
    for hard, cells in (
        (np.flatnonzero(finite[rows] & behind), QUADRATURE_SPLITS - 1),
        (np.flatnonzero(finite[rows] & ~behind), QUADRATURE_SPLITS),
    ):
        hit = on.take(hard)
        edges = split_uniform_in_sigma(plume[0], hit, cell_end[hard], b[hard], cells)
        tau = segment_depth(plume, hit, edges)
        depth[hard] = tau.sum(axis=1)
        q_cells = droplet_q(spec, plume[0].species, 0.5 * (edges[:, 1:] + edges[:, :-1]))
        depth_var[hard] = (q_cells * tau).sum(axis=1)
    hard = np.flatnonzero(finite[rows] & behind)  # plus the front cell [t0, cell start]
    q_front = droplet_q(spec, plume[0].species, 0.5 * (cell_start[hard] + a[hard]))
    depth[hard] = depth[hard] + front[hard]
    depth_var[hard] = depth_var[hard] + q_front * front[hard]
    keep = finite[rows] | echo
    return Crossings(
        rows[keep],
        a[keep],
        depth[keep],
        depth_var[keep],
        cell_start[keep],
        cell_end[keep],
        front[keep],
        cell_depth[keep],
        cell_q[keep],
        echo[keep],
        parts[keep],
    )


def echo_cell(
    plume: list[TrackPlume], rays: BodyRays, t0: Array, t1: Array, pulse_m: float, echo_m: float
) -> tuple[Array, Array, Array, Array]:
    """The echo cell [start, end] (each (B,)) of each body-frame crossing [t0, t1], its expected depth in
    front, [t0, start], and its own (`segment_depth`).

    The soft echo of a cloud comes from where the received power along the beam peaks: the backscatter
    profile alpha / r^2 times the two-way transmission, convolved with the pulse (Hahner et al. 2021). It
    is placed on the one of the candidate cells one pulse length long (clipped to the crossing) of the
    largest (1 - e^(-2 tau_cell)) e^(-2 tau_front) / r_mid^2 (the echo of a uniform cell in units of
    pi / (2 S), behind the cloud in front): the entry cell [t0, t0 + D] and, per track, the cell centred
    on the beam's closest approach to the track in y, where the lateral density peaks (a beam across the
    plume meets its cloud there, metres behind the wedge's edge); candidates starting beyond echo_m are
    not placed. The first of equal scores wins."""
    hi = np.maximum(t0, t1 - pulse_m)
    best = np.full(len(t0), -np.inf)
    out = [t0, t0, np.zeros(len(t0)), np.zeros(len(t0))]
    for k in range(len(plume) + 1):
        if k == 0:
            start = t0
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                centre = (plume[k - 1].track_y_m - rays.y) / rays.dy
            start = np.minimum(np.maximum(centre - 0.5 * pulse_m, t0), hi)
            start = np.where(np.isnan(start), t0, start)
        end = np.minimum(start + pulse_m, t1)
        depth = segment_depth(plume, rays, np.column_stack([start, end]))[:, 0]
        front = np.zeros(len(t0))
        ahead = np.flatnonzero(start > t0)
        front[ahead] = segment_depth(plume, rays.take(ahead), np.column_stack([t0[ahead], start[ahead]]))[
            :, 0
        ]
        mid = 0.5 * (end + start)
        score = np.where(start < echo_m, -np.expm1(-2.0 * depth) * np.exp(-2.0 * front) / (mid * mid), -1.0)
        better = score > best
        best = np.where(better, score, best)
        out = [np.where(better, new, old) for new, old in zip((start, end, front, depth), out, strict=True)]
    return out[0], out[1], out[2], out[3]


def droplet_q(spec: LidarSpec, species: PlumeSpecies, range_m: Array) -> Array:
    """Q f of one droplet at range_m: it intercepts f = min(a / A_b(r), 1) of the beam (a its
    cross-section, A_b the beam's) and removes Q f of it."""
    f = np.minimum((species.diameter_mm * 1e-3 / beam_diameter_m(spec, range_m)) ** 2, 1.0)
    return EXTINCTION_EFFICIENCY * f


@dataclass(frozen=True, eq=False)
class BodyRays:
    """B beams o + t d as contiguous columns (m; d a unit vector): x, y, z of o and dx, dy, dz of d."""

    x: Array
    y: Array
    z: Array
    dx: Array
    dy: Array
    dz: Array

    @staticmethod
    def of(origins_m: Array, directions: Array) -> BodyRays:
        """From origins (B, 3) and directions (B, 3)."""
        o, d = np.asarray(origins_m, np.float64), np.asarray(directions, np.float64)
        return BodyRays(
            *(np.ascontiguousarray(c) for c in (o[:, 0], o[:, 1], o[:, 2], d[:, 0], d[:, 1], d[:, 2]))
        )

    def take(self, rows: Array) -> BodyRays:
        return BodyRays(self.x[rows], self.y[rows], self.z[rows], self.dx[rows], self.dy[rows], self.dz[rows])

    def to_body(self, poses: PosesAt, group: Array) -> BodyRays:
        """World-frame beams into a body frame of poses (heading about z, centre) at each beam's group."""
        c, s = poses.cos[group], poses.sin[group]
        ex = self.x - poses.centre[:, 0][group]
        ey = self.y - poses.centre[:, 1][group]
        return BodyRays(
            c * ex + s * ey,
            c * ey - s * ex,
            self.z - poses.centre[:, 2][group],
            c * self.dx + s * self.dy,
            c * self.dy - s * self.dx,
            self.dz,
        )


def wedge_interval(plume: list[TrackPlume], rays: BodyRays, t_lo: float, t_hi: Array) -> tuple[Array, Array]:
    """The part [t0, t1] (each (B,)) of the body-frame beams, t in [t_lo, t_hi], inside the plume's wedge
    0 <= s <= T, 0 <= z <= top(s), with the age s = (x_r - x) / v, and within 5 sigma_y(T) of its tracks
    (the rest carries < e^-12 of the mass); t1 <= t0: no crossing. Each condition is linear in t
    (a + b t >= 0), so the crossing is exact."""
    p = plume[0]
    v, v_t = p.speed_mps, p.species.fall_speed_mps
    lo, hi = _band(plume)
    s_o, s_dot = (p.rear_x_m - rays.x) / v, rays.dx * (-1.0 / v)
    t0 = np.full(len(rays.x), float(t_lo))
    t1 = np.array(t_hi, dtype=np.float64, copy=True)
    conditions = (
        (s_o, s_dot),
        (p.lifetime_s - s_o, -s_dot),
        (rays.z, rays.dz),
        (p.height_m - v_t * s_o - rays.z, -v_t * s_dot - rays.dz),
        (rays.y - lo, rays.dy),
        (hi - rays.y, -rays.dy),
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        for a, b in conditions:
            root = -a / b
            np.maximum(t0, np.where(b > 0, root, -np.inf), out=t0)
            np.minimum(t1, np.where(b < 0, root, np.inf), out=t1)
            t1[(b == 0) & (a < 0)] = -np.inf
    return t0, t1


def _band(plume: list[TrackPlume]) -> tuple[float, float]:
    """The y band (lo, hi) within TRACK_TAIL_SIGMAS sigma_y(T) of the plume's tracks."""
    p = plume[0]
    reach = TRACK_TAIL_SIGMAS * float(p.sigma_y_m(np.array(p.lifetime_s)))
    return min(q.track_y_m for q in plume) - reach, max(q.track_y_m for q in plume) + reach


def _wedge_constants(plume: list[TrackPlume]) -> Array:
    """(7,) the wedge of spray_kernel.sweep_plumes: x_r, v, v_t, T, H, and the band lo, hi."""
    p = plume[0]
    lo, hi = _band(plume)
    return np.array(
        [p.rear_x_m, p.speed_mps, p.species.fall_speed_mps, p.lifetime_s, p.height_m, lo, hi], np.float64
    )


def _spread_constants(p: TrackPlume) -> tuple[float, float, float, float]:
    """x_r, v, sigma_0^2 and 2 K of the kernels' sigma_y(s) = sqrt(sigma_0^2 + 2 K s)."""
    return p.rear_x_m, p.speed_mps, p.sigma0_m**2, 2.0 * p.diffusivity_m2_s


def split_uniform_in_sigma(p: TrackPlume, rays: BodyRays, t0: Array, t1: Array, cells: int) -> Array:
    """(B, cells + 1) edges between t0 and t1 (B,) with sigma_y uniform across them: sigma^2 is linear in
    the age and the age in t, so t_k - t0 is proportional to sigma_k^2 - sigma_0^2 (uniform t if the age
    does not change along the beam)."""
    sa = p.sigma_y_m(np.clip((p.rear_x_m - (rays.x + t0 * rays.dx)) / p.speed_mps, 0.0, None))
    sb = p.sigma_y_m(np.clip((p.rear_x_m - (rays.x + t1 * rays.dx)) / p.speed_mps, 0.0, None))
    k = np.arange(cells + 1)[None, :] / cells
    w = k * (2.0 * sa[:, None] + k * (sb - sa)[:, None]) / (sa + sb)[:, None]
    return t0[:, None] + (t1 - t0)[:, None] * w


def segment_depth(plume: list[TrackPlume], rays: BodyRays, edges: Array) -> Array:
    """(B, C) expected one-way optical depth of the plume's tracks on the beam cells between edges (B, C+1)
    (all inside the wedge); `_segment_depth`, in blocks of rows that keep its temporaries in cache."""
    out = np.empty((len(edges), edges.shape[1] - 1))
    for i in range(0, len(edges), BLOCK_ROWS):
        j = slice(i, i + BLOCK_ROWS)
        out[j] = _segment_depth(plume, rays.x[j], rays.y[j], rays.dx[j], rays.dy[j], edges[j])
    return out


def _segment_depth(plume: list[TrackPlume], x: Array, y0: Array, dx: Array, dy: Array, edges: Array) -> Array:
    """The optical depth of `segment_depth`. Per cell, with sigma_m the lateral spread at the cell's middle:

        integral phi(y(t); sigma(s(t))) dt ~= kappa (Phi(u_b) - Phi(u_a)) / d_y,  u = (y - y_track) / sigma_m,
        kappa = 2 sigma_m / (sigma_a + sigma_b),

    exact for a beam across the track (sigma constant) and for one along it (the integral of 1 / sigma(s)
    is 2 dt / (sigma_a + sigma_b)); alpha = extinction_per_kg (m' / H) phi. A cell beyond TRACK_TAIL_SIGMAS
    of a track on one side (both |u| > 5) gets nothing of it: its mean phi is < phi(5) = 1.5e-6, e^-12.5
    of the peak, the truncation of the tracks' 5 sigma band (`wedge_interval`)."""
    p = plume[0]
    ages = np.clip((p.rear_x_m - (x[:, None] + edges * dx[:, None])) / p.speed_mps, 0.0, None)
    sigma = p.sigma_y_m(ages)
    sigma_m = p.sigma_y_m(0.5 * (ages[:, 1:] + ages[:, :-1]))  # the age is linear along the beam
    dt = edges[:, 1:] - edges[:, :-1]
    kappa = 2.0 * sigma_m / (sigma[:, 1:] + sigma[:, :-1])
    y = y0[:, None] + edges * dy[:, None]
    inv = 1.0 / sigma_m
    du = (y[:, 1:] - y[:, :-1]) * inv
    du[np.abs(du) < 1e-9] = 1e-9  # a beam along the track: the mean is phi(u_a)
    weight = dt * inv / du  # (Phi(u_b) - Phi(u_a)) weight = mean phi over the cell, times dt / sigma_m
    lateral = np.zeros_like(dt)
    for q in plume:
        ua = (y[:, :-1] - q.track_y_m) * inv
        ub = ua + du
        beyond = np.minimum(ua, ub) > TRACK_TAIL_SIGMAS
        beyond |= np.maximum(ua, ub) < -TRACK_TAIL_SIGMAS
        lateral += np.where(beyond, 0.0, (normal_cdf(ub) - normal_cdf(ua)) * weight)
    return _depth_scale(p) * kappa * lateral


def normal_cdf(u: Array) -> Array:
    """Phi(u) by cubic Hermite interpolation of the normal tail Q(|u|) and its slope -phi, tabulated every
    h = 1/64 sigma to 8.5 sigma (spray_kernel.TAIL; error < h^4 max|d4Q/dx4| / 384 = 6e-11, and smooth, so
    differences of nearby values keep their precision). No exp: spray_kernel._cdf, the same operations,
    gives the same floats."""
    k = spray_kernel
    pos = np.minimum(np.abs(u) * (1.0 / k.TAIL_STEP), float(k.LAST))
    i = np.minimum(pos.astype(np.int64), k.LAST - 1)
    t = pos - i
    t2 = t * t
    t3 = t2 * t
    q = (
        k.TAIL[i] * (2.0 * t3 - 3.0 * t2 + 1.0)
        + k.TAIL_SLOPE[i] * (t3 - 2.0 * t2 + t)
        + k.TAIL[i + 1] * (3.0 * t2 - 2.0 * t3)
        + k.TAIL_SLOPE[i + 1] * (t3 - t2)
    )
    return np.where(u < 0, q, 1.0 - q)


def part_edges(start_m: Array, end_m: Array, parts: int) -> Array:
    """(E, parts + 1) edges of echo cells [start, end] (each (E,)) cut into equal parts."""
    return start_m[:, None] + (end_m - start_m)[:, None] * (np.arange(parts + 1) / parts)[None, :]


def profile_echo(
    model: WeatherModel,
    species: PlumeSpecies,
    edges: Array,
    parts: Array,
    front: Array,
    alpha_per_m: float,
    compiled: bool = True,
) -> tuple[Array, Array]:
    """Peak soft echo (E,) of echo cells cut into M parts (edges (E, M + 1), m) holding the drawn depths
    parts (E, M) behind the drawn depth front (E,), in units of rho / R^2, and the range (E,) of the peak.

    Hahner's soft-target integral P(R0) = (pi / S) integral K(R0 - r) alpha(r) xi(r) T^2(r) / r^2 dr
    (K the pulse kernel cos^2(pi (R0 - r) / (c tau_H)) on |R0 - r| <= c tau_H / 2, T^2 the two-way
    transmission from the plume's entry) over the drawn profile: part j (uniform, depth x_j) gives
    (pi / S) (1 - e^(-2 x_j)) / 2 K(R0 - r_j) xi(r_j) T_j^2 / r_j^2 at the centroid r_j of its own
    extinction weight e^(-2 alpha (r - e_j)) (the midpoint for a thin part, its near edge for a thick
    one; T_j^2 = e^(-2 (front + x_<j) - 2 alpha_atm r_j)), so the thin limit is the midpoint rule of the
    integral and the thick limit (pi / (2 S)) xi / r^2 (intensity up to pi / (2 S)). The peak is taken
    over 2 M + 1 ranges spanning the cell (half a part apart): with theta = 2 pi R / (c tau_H),
    K = (1 + cos theta_0 cos theta_j + sin theta_0 sin theta_j) / 2 within the support, so each range and
    each part needs its own cosine and sine only; the sums over the parts by spray_kernel.peak_echo
    (compiled) or its numpy reference `_peak_echo_numpy`, the same floats."""
    n_parts = parts.shape[1]
    width = edges[:, 1:] - edges[:, :-1]
    k = 2.0 * parts
    with np.errstate(divide="ignore", invalid="ignore"):
        grow = np.expm1(k)
        centroid = np.where(k > 1e-6, 1.0 / k - 1.0 / grow, 0.5 - k / 12.0)  # of e^(-k u) on [0, 1]
        area = np.where(k > 40.0, 1.0, grow / (1.0 + grow))  # 1 - e^(-k)
    r = edges[:, :-1] + width * centroid
    ahead = front[:, None] + np.cumsum(parts, axis=1) - parts
    strength = (
        math.pi
        / species.lidar_ratio_sr
        * 0.5
        * area
        * np.exp(-2.0 * ahead - 2.0 * alpha_per_m * r)
        * overlap(model, r)
        / (r * r)
    )
    grid = np.linspace(0.0, 1.0, 2 * n_parts + 1)
    r0 = np.ascontiguousarray(edges[:, :1] + (edges[:, -1:] - edges[:, :1]) * grid[None, :])  # (E, G)
    turn = 2.0 * math.pi / model.pulse_length_m
    first, step = turn * r0[:, 0], turn * (r0[:, 1] - r0[:, 0])  # theta_0 of the ranges by rotation
    c = np.ascontiguousarray
    sweep = spray_kernel.peak_echo if compiled else _peak_echo_numpy
    power, best = sweep(
        r0,
        c(np.cos(first)),
        c(np.sin(first)),
        c(np.cos(step)),
        c(np.sin(step)),
        c(r),
        c(strength),
        c(strength * np.cos(turn * r)),
        c(strength * np.sin(turn * r)),
        0.5 * model.pulse_length_m,
    )
    return power, r0[np.arange(len(best)), best]


def _peak_echo_numpy(
    r0: Array,
    cos_first: Array,
    sin_first: Array,
    cos_step: Array,
    sin_step: Array,
    r: Array,
    strength: Array,
    s_cos: Array,
    s_sin: Array,
    half_m: float,
) -> tuple[Array, Array]:
    """The peak over the ranges r0 (E, G) of P(R0) = sum_j s_j (1 + cos theta_0 cos theta_j + sin theta_0
    sin theta_j) / 2 over the parts (r, s_j, s_j cos theta_j, s_j sin theta_j, each (E, M)) within
    half_m of R0, theta_0 of range g the first range's turned g times by the step (cos, sin of both
    (E,)): (power (E,), index of its range in r0), the parts summed in order (the reference of
    spray_kernel.peak_echo)."""
    cos0, sin0 = np.empty(r0.shape), np.empty(r0.shape)
    c, s = cos_first, sin_first
    for g in range(r0.shape[1]):
        if g > 0:
            c, s = c * cos_step - s * sin_step, s * cos_step + c * sin_step
        cos0[:, g], sin0[:, g] = c, s
    total, cos_sum, sin_sum = (np.zeros(r0.shape) for _ in range(3))
    for m in range(r.shape[1]):
        inside = np.abs(r0 - r[:, m : m + 1]) <= half_m
        total = np.where(inside, total + strength[:, m : m + 1], total)
        cos_sum = np.where(inside, cos_sum + s_cos[:, m : m + 1], cos_sum)
        sin_sum = np.where(inside, sin_sum + s_sin[:, m : m + 1], sin_sum)
    power = 0.5 * (total + cos0 * cos_sum + sin0 * sin_sum)
    best = np.argmax(power, axis=1)
    return power[np.arange(len(best)), best], best


def _particles(
    rows: Array, range_m: Array, depth: Array, power: Array, intensity: Array, kind: int, source: int
) -> Particles:
    m = len(rows)
    return Particles(
        np.asarray(rows, np.int64),
        np.asarray(range_m, np.float64),
        np.asarray(depth, np.float64),
        np.asarray(power, np.float64),
        np.asarray(intensity, np.float64),
        np.full(m, kind, np.uint8),
        np.full(m, source, np.int32),
    )
