"""DoGFlow as a short list of numbered pure stages: `estimate_flow(pair, config) -> FlowEstimate`."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from dogflow.config import AssociationConfig, DoGFlowConfig
from dogflow.errors import InputError
from dogflow.frame import FramePair
from dogflow.neighbours import Backend
from dogflow.stages.association import adaptive_radius, associate
from dogflow.stages.ground import remove_ground
from dogflow.stages.lidar_clustering import (
    cluster_lidar,
    is_high_intensity,
    nearest_input,
    reassign_low,
    split_intensity,
)
from dogflow.stages.lsq import ClusterVelocities, estimate_velocities, median_ratio_rhs
from dogflow.stages.propagation import (
    Candidates,
    assemble_flow,
    candidate_velocities,
    disambiguate,
    majority_vote,
    point_tables,
)
from dogflow.stages.radar import (
    CompensatedRadar,
    classify_dynamic,
    cluster_ccl,
    compensate_doppler,
)

Array = np.ndarray


@dataclass
class StageTimer:
    """Optional observer of the pipeline: wall time per stage, seconds (stages themselves time nothing)."""

    seconds: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start


@contextmanager
def _untimed(name: str) -> Iterator[None]:
    yield


@dataclass(frozen=True, eq=False, kw_only=True)
class FlowEstimate:
    """The flow of `pair.current` and every intermediate. N lidar points, M radar points, K radar clusters,
    C lidar clusters. Lidar cluster labels: >= 0 cluster, -1 HDBSCAN noise, -2 not clustered.

    flow_m (N, 3) float64 incl. ego motion; lidar_dynamic (N,) bool; point_velocity_mps (N, 3) float64.
    radar: compensation, radar_dynamic (M,) bool, radar_cluster (M,) int64 (-1 static), cluster_velocities
    (K rows), radar_velocity_mps (M, 3) velocity handed to lidar (zero for static / dropped / rejected).
    lidar: ground, ego_box (N,) bool; vote_radar (N,) int64 associated radar point (-1 none);
    noise_radar (N,) int64 associated radar point (dynamic, or any with noise_targets "all") within the
    noise radius (-1 none);
    cluster_input, low (N,) bool; cluster_label (N,) int64 after reassignment; seed (N,) bool;
    cluster_dynamic (C,) bool; vote_counts (C, 2) [dynamic, total]; candidates (stage 11).
    next_ground, next_ego_box (N_next,) bool: the next scan's ground and ego-box masks (stage 5).
    """

    config: DoGFlowConfig
    dt_s: float
    ego_motion: Array
    compensation: CompensatedRadar
    radar_dynamic: Array
    radar_cluster: Array
    cluster_velocities: ClusterVelocities
    radar_velocity_mps: Array
    ground: Array
    ego_box: Array
    vote_radar: Array
    noise_radar: Array
    cluster_input: Array
    low: Array
    seed: Array
    cluster_label: Array
    cluster_dynamic: Array
    vote_counts: Array
    candidates: Candidates
    lidar_dynamic: Array
    point_velocity_mps: Array
    flow_m: Array
    next_ground: Array
    next_ego_box: Array


def _check_pair(pair: FramePair) -> None:
    where = f"frame pair {pair.current.timestamp_us} -> {pair.next.timestamp_us}"
    if not pair.dt_s > 0:
        raise InputError(
            f"{where}: time step {pair.dt_s} s; the next frame must be later than the current one"
        )
    if len(pair.current.lidar) == 0:
        raise InputError(f"{where}: the current lidar scan is empty; DoGFlow needs lidar points")


def estimate_flow(
    pair: FramePair,
    config: DoGFlowConfig,
    timer: StageTimer | None = None,
    current_ground: tuple[Array, Array] | None = None,
    previous: tuple[Array, float] | None = None,
) -> FlowEstimate:
    """Run DoGFlow on one frame pair. Pure: the same inputs give bit-identical outputs.

    current_ground: (ground, ego_box) of `pair.current` when already known, i.e. the previous pair's
    `next_ground`, `next_ego_box` (a sequence runner saves one ground segmentation per pair).
    previous: (ego_motion, dt_s) of the pair before, for the ego twist at each radar's scan time.
    """
    _check_pair(pair)
    t = timer if timer is not None else _untimed
    cur, nxt = pair.current, pair.next
    lidar, radar = cur.lidar, cur.radar
    ego_motion, dt = pair.ego_motion, pair.dt_s
    nb = config.association.neighbours
    ac = config.association
    pts = lidar.points_m

    with t("1 ego compensation"):
        comp = compensate_doppler(
            radar.points_m,
            radar.vrel_mps,
            radar.radar_id,
            radar.ego_T_radar,
            ego_motion,
            dt,
            config.radar,
            radar.time_offset_s.astype(np.float64),
            previous,
            radar.transform_kind,
        )
    with t("2 dynamic radar"):
        radar_dynamic = classify_dynamic(comp, config.radar)
    with t("3 CCL"):
        feature = comp.v_comp_vector_mps if config.ccl.velocity_feature == "compensated" else radar.vrel_mps
        radar_cluster = cluster_ccl(radar.points_m, feature, radar_dynamic, config.ccl, nb)
    with t("4 velocity LSQ"):
        if config.velocity.rhs == "median_ratio":
            rhs = median_ratio_rhs(comp.vrel_vector_mps, comp.los_radar)  # stage 1's vector, not recomputed
        else:
            rhs = comp.v_comp_mps
        vel = estimate_velocities(comp.los_ego, rhs, radar_cluster, radar.points_m, config.velocity)
        radar_velocity = _radar_point_velocity(radar_cluster, vel, config.ccl.drop_first_cluster)
    with t("5 ground removal"):
        ground, ego_box = current_ground if current_ground is not None else remove_ground(pts, config.ground)
        next_ground, next_ego = remove_ground(nxt.lidar.points_m, config.ground)
    with t("6 association"):
        candidate = ~ground & ~ego_box
        cand = np.flatnonzero(candidate)  # every query of this stage is a candidate: gathered once
        cand_pts = pts[cand]
        rng = np.linalg.norm(cand_pts, axis=1)
        r_max = ac.range_max_m if ac.range_max_m is not None else _frame_range_max(pts, rng, ac)
        dyn_idx = np.flatnonzero(radar_dynamic)
        targets = np.arange(len(radar)) if ac.vote_targets == "all" else dyn_idx
        vote_radar = _associate_subset(
            len(pts),
            cand,
            cand_pts,
            adaptive_radius(rng, ac.min_m, ac.max_m, r_max, ac.squared),
            radar.points_m,
            targets,
            nb,
            ac.workers,
        )
        low = ~is_high_intensity(lidar.intensity[cand], config.lidar.intensity_threshold)
        noise_radar = _associate_subset(
            len(pts),
            cand[low],
            cand_pts[low],
            adaptive_radius(rng[low], ac.min_m, ac.noise_max_m, r_max, ac.squared),
            radar.points_m,
            dyn_idx if ac.noise_targets == "dynamic" else np.arange(len(radar)),
            nb,
            ac.workers,
        )
    with t("7 intensity split"):
        cluster_input, low = split_intensity(
            lidar.intensity, candidate, noise_radar >= 0, config.lidar.intensity_threshold
        )
        near = nearest_input(pts, low, cluster_input, config.lidar.reassign_max_m, nb, ac.workers)
        seed = _seeds(cluster_input, low, near, vote_radar, radar_dynamic)
    with t("8 HDBSCAN"):
        labels = cluster_lidar(pts, lidar.intensity, cluster_input, seed, config.lidar)
    with t("9 reassignment"):
        labels = reassign_low(labels, near)
    with t("10 majority vote"):
        cluster_dynamic, counts = majority_vote(
            labels, vote_radar, radar_dynamic, config.propagation.dynamic_fraction
        )
    with t("11 disambiguation"):
        cand_cluster, cand_velocity = candidate_velocities(
            labels,
            vote_radar,
            cluster_dynamic,
            radar_velocity,
            radar_dynamic,
            config.propagation.candidates_include_static,
        )
        next_pts = nxt.lidar.points_m[~next_ground & ~next_ego]
        cands = disambiguate(
            pts,
            labels,
            len(cluster_dynamic),
            cand_cluster,
            cand_velocity,
            next_pts,
            ego_motion,
            dt,
            config.propagation,
            nb,
            ac.workers,
        )
    with t("12 flow assembly"):
        lidar_dynamic, point_velocity = point_tables(labels, cluster_dynamic, cands.cluster_velocity_mps)
        flow = assemble_flow(
            pts, point_velocity, lidar_dynamic, ego_motion, dt, config.propagation.flow_compose
        )
    return FlowEstimate(
        config=config,
        dt_s=dt,
        ego_motion=ego_motion,
        compensation=comp,
        radar_dynamic=radar_dynamic,
        radar_cluster=radar_cluster,
        cluster_velocities=vel,
        radar_velocity_mps=radar_velocity,
        ground=ground,
        ego_box=ego_box,
        vote_radar=vote_radar,
        noise_radar=noise_radar,
        cluster_input=cluster_input,
        low=low,
        seed=seed,
        cluster_label=labels,
        cluster_dynamic=cluster_dynamic,
        vote_counts=counts,
        candidates=cands,
        lidar_dynamic=lidar_dynamic,
        point_velocity_mps=point_velocity,
        flow_m=flow,
        next_ground=next_ground,
        next_ego_box=next_ego,
    )


def _frame_range_max(points_m: Array, candidate_range_m: Array, config: AssociationConfig) -> float:
    """r_max of the association law from the frame: the farthest lidar point of points_m (N, 3), or the
    farthest non-ground point outside the ego box (`range_max_points = "non_ground"`, their ranges
    candidate_range_m); 1.0 when there is none."""
    if config.range_max_points == "scan":
        return float(np.linalg.norm(points_m, axis=1).max()) if len(points_m) else 1.0
    return float(candidate_range_m.max()) if len(candidate_range_m) else 1.0


def _radar_point_velocity(radar_cluster: Array, vel: ClusterVelocities, drop_first: bool) -> Array:
    """(M, 3) velocity of each radar point's cluster; zero for static points (and cluster 0 when dropped)."""
    out = np.zeros((len(radar_cluster), 3))
    member = radar_cluster >= 0
    out[member] = vel.velocity_mps[radar_cluster[member]]
    if drop_first:
        out[radar_cluster == 0] = 0.0  # released bug: label 0 skipped, its points keep velocity 0
    return out


def _associate_subset(
    n_points: int,
    query_idx: Array,
    query_m: Array,
    radius_m: Array,
    radar_points_m: Array,
    targets: Array,
    backend: Backend,
    workers: int,
) -> Array:
    """(n_points,) int64 index into the radar scan of each query point's nearest target radar point (-1 for
    the others and where none is within its radius). query_idx (Q,) the queries' point indices, query_m
    (Q, 3) their positions, radius_m (Q,)."""
    out = np.full(n_points, -1, np.int64)
    if len(query_idx) == 0 or len(targets) == 0:
        return out
    j, _ = associate(query_m, radius_m, radar_points_m[targets], backend, workers)
    out[query_idx] = np.where(j >= 0, targets[np.maximum(j, 0)], -1)
    return out


def _seeds(cluster_input: Array, low: Array, near: Array, vote_radar: Array, radar_dynamic: Array) -> Array:
    """(N,) bool input points whose cluster can become dynamic: associated with a dynamic radar point, or
    the nearest input point of a low point that is (it joins that cluster and brings its vote)."""
    dyn_vote = np.zeros(len(vote_radar), bool)
    has = vote_radar >= 0
    dyn_vote[has] = radar_dynamic[vote_radar[has]]
    seed = cluster_input & dyn_vote
    carriers = low & dyn_vote & (near >= 0)
    seed[near[carriers]] = True
    return seed
