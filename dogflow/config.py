"""DoGFlow configuration: frozen, keyword-only dataclasses in SI units, and the named presets.

Every default cites its source: [paper §X] = the text of `shared/paper/dogflow-paper.tex`,
[released] = the effective behaviour of the authors' released code as documented in
`shared/reference/dogflow.md` (its per-frame radar units converted to m/s at 10 Hz), [ours] = a choice of
this implementation where neither says. `docs/dogflow-configs.md` tabulates every paper-vs-released
difference. Sweeps use `dataclasses.replace`; `preset(name)` returns a named preset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

from dogflow.errors import InputError
from dogflow.validation import bounded, choice, flag, integer, real, text, validate, vector

Compensation = Literal["rigid", "ego_velocity", "translation", "translation_next"]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True, kw_only=True)
class RadarConfig:
    """Stages 1-2: ego-motion compensation of the Doppler and the dynamic test.

    compensation: "rigid" [ours] the sensor's own velocity v_ego + ω × r_sensor from the pose change (lever
        arm and rotation included); "ego_velocity" [paper Eq. 1] v_ego of the reference point only;
        "translation" the translation of the pose change over Δt only, in ego axes at t (inv(M)[:3, 3]);
        "translation_next" [released] the same in ego axes at t + Δt (-M[:3, 3]); equal without rotation.
    dynamic_test: "norm" [paper Eq. 2] |v_comp| > δ_dyn; "any_component" [released] any |v_comp u|_xyz > δ_dyn
        with u the line of sight in the radar's own frame.
    """

    # [ours]; paper formula and released variants as switches
    compensation: Compensation = bounded(
        "rigid", choice("rigid", "ego_velocity", "translation", "translation_next")
    )
    # [paper Eq. 2]
    dynamic_test: Literal["norm", "any_component"] = bounded("norm", choice("norm", "any_component"))
    # δ_dyn [paper §Implementation Details]
    dynamic_threshold_mps: float = bounded(0.05, real(0, 100, unit="m/s"))
    # on files with static (rig) radar transforms: each detection moved back to its radar's own scan time
    # (`radar_dt`) before its line of sight is taken [ours]; per-sweep transforms (as the released
    # preprocessing writes them) carry the scan-time geometry already, and then this does nothing
    scan_time_geometry: bool = bounded(True, flag())
    # with rigid compensation, the ego twist at each scan time interpolated between the previous and this
    # pair's pose changes (exact for constant acceleration) [ours]; both sources use one pose change
    twist_interpolation: bool = bounded(True, flag())
    # how the measured vrel vector enters: "projected" [paper Eq. 1] v_meas = vrel·u, a scalar; "vector"
    # [released] the vector vrel + (u_ego·v_sensor) u_radar in the radar frame: `any_component` tests its
    # components and `velocity.rhs = "median_ratio"` divides it by u (differs from "projected" wherever vrel
    # is not parallel to the line of sight computed from the position)
    vrel_use: Literal["projected", "vector"] = bounded("projected", choice("projected", "vector"))


@dataclass(frozen=True, kw_only=True)
class CCLConfig:
    """Stage 3: connected components of dynamic radar points on the spatial + Doppler graph (paper Eq. 3)."""

    # δ_spatial [paper §Implementation Details]
    spatial_m: float = bounded(3.0, real(0, 1000, lo_open=True, unit="m"))
    # δ_velocity [paper §Implementation Details]
    velocity_mps: float = bounded(1.5, real(0, 1000, lo_open=True, unit="m/s"))
    # "compensated": |v_comp,j u_j - v_comp,m u_m| in ego axes [paper Eq. 3];
    # "raw_vrel": |vrel_j - vrel_m| of the raw sensor-frame vectors [released]
    velocity_feature: Literal["compensated", "raw_vrel"] = bounded(
        "compensated", choice("compensated", "raw_vrel")
    )
    # the released code's skipped label 0 [released bug], off by default
    drop_first_cluster: bool = bounded(False, flag())


@dataclass(frozen=True, kw_only=True)
class VelocityConfig:
    """Stage 4: per-cluster 3D velocity by bounded least squares (paper Eq. 4, trust-region reflective)."""

    # [released] bounds -4,-4,-0.2 m/frame; the paper gives none
    lower_mps: Vec3 = bounded((-40.0, -40.0, -2.0), vector(3, -1000, 1000, unit="m/s"))
    # [released]
    upper_mps: Vec3 = bounded((40.0, 40.0, 2.0), vector(3, "lower_mps", 1000, lo_open=True, unit="m/s"))
    # [paper] none; [released] |v| >= 40 m/s -> velocity set to 0
    max_speed_mps: float | None = bounded(None, real(0, 1000, lo_open=True, unit="m/s", optional=True))
    # [paper cites Branch et al. 1999 = scipy lsq_linear 'trf']
    method: Literal["trf", "bvls"] = bounded("trf", choice("trf", "bvls"))
    # "batched": one batched SVD solve, exact bounded solve only where a bound is active [ours];
    # "per_cluster": `lsq_linear` on every cluster (the straightforward reference path)
    solver: Literal["batched", "per_cluster"] = bounded("batched", choice("batched", "per_cluster"))
    # right-hand side b_j: "v_comp" [paper Eq. 4] the compensated range rate; "median_ratio" [released] the
    # median over x, y, z of the compensated vrel vector divided by u_radar + 1e-7, in float32
    rhs: Literal["v_comp", "median_ratio"] = bounded("v_comp", choice("v_comp", "median_ratio"))
    # None: solved in m/s; a frame length [released 0.1 s]: solved for the displacement per frame (b and the
    # bounds times frame_s, the solution kept in float32 and divided back): bounded solves of rank-deficient
    # clusters stop at other points in the two scalings, and the speed limit sees the float32 value
    frame_s: float | None = bounded(None, real(0, 10, lo_open=True, unit="s", optional=True))


@dataclass(frozen=True, kw_only=True)
class GroundConfig:
    """Stage 5: ground removal (`linefit`, as the released code; the paper cites GroundGrid) and ego box."""

    method: Literal["linefit", "none"] = bounded("linefit", choice("linefit", "none"))  # [released]
    # z of the road surface in the ego frame, passed to linefit as its sensor height (= -ground_z_m);
    # linefit only labels ground near z = -height, so this must match the data [ours]
    # [ours] ego origin on the road (the simulator's convention)
    ground_z_m: float = bounded(0.0, real(-10, 10, unit="m"))
    # linefit `r_min` [released config]
    r_min_m: float = bounded(0.0, real(0, "r_max_m", hi_open=True, unit="m"))
    r_max_m: float = bounded(100.0, real(0, 1000, lo_open=True, unit="m"))  # [released]
    n_bins: int = bounded(160, integer(1, 4096))  # [released]
    n_segments: int = bounded(360, integer(1, 4096))  # [released]
    max_dist_to_line_m: float = bounded(0.2, real(0, 10, lo_open=True, unit="m"))  # [released]
    min_slope: float = bounded(0.0, real(-10, 10))  # linefit default
    max_slope: float = bounded(0.1, real("min_slope", 10))  # [released]
    max_fit_error_m: float = bounded(0.1, real(0, 10, lo_open=True, unit="m"))  # [released]
    long_threshold_m: float = bounded(2.0, real(0, 1000, lo_open=True, unit="m"))  # [released]
    max_long_height_m: float = bounded(0.3, real(0, 100, unit="m"))  # [released]
    max_start_height_m: float = bounded(0.2, real(0, 100, unit="m"))  # [released]
    # linefit default
    line_search_angle_rad: float = bounded(0.33, real(0, math.pi, lo_open=True, unit="rad"))
    # [ours] the target machine has 2 cores; labels do not depend on it
    n_threads: int = bounded(2, integer(1, 256))
    # ego-vehicle points removed first: x in (-3.5, 7), y in (-2, 2) [released]
    ego_box_min_m: tuple[float, float] = bounded((-3.5, -2.0), vector(2, -1000, 1000, unit="m"))
    ego_box_max_m: tuple[float, float] = bounded((7.0, 2.0), vector(2, "ego_box_min_m", 1000, unit="m"))


@dataclass(frozen=True, kw_only=True)
class AssociationConfig:
    """Stage 6: range-adaptive nearest-radar association of each lidar point.

    radius(r) = min_m + (max_m - min_m) * min(r / r_max, 1), r = |p| (3D); with `squared` [released] the
    squared distance is compared with that value, i.e. the effective radius is sqrt(radius(r)).
    The noise filter (stage 7) uses the same law with `noise_max_m` as the upper end.
    """

    min_m: float = bounded(0.1, real(0, "max_m", unit="m"))  # δ_adaptive^min [paper §Implementation Details]
    max_m: float = bounded(5.0, real(0, 1000, unit="m"))  # δ_adaptive^max [paper §Implementation Details]
    # None -> the farthest lidar point of the current frame [released]; the paper gives no r_max:
    # [ours] ≈ the long-range lidar's range (sensors-and-weather.md)
    range_max_m: float | None = bounded(200.0, real(0, 1e5, lo_open=True, unit="m", optional=True))
    # [paper] distances; [released] squared distances vs the same thresholds
    squared: bool = bounded(False, flag())
    # [paper] one association law; [released] 3.0 (squared) for the noise filter
    noise_max_m: float = bounded(5.0, real("min_m", 1000, unit="m"))
    # which radar points the vote association looks at: "all" (static and dynamic: makes the paper's
    # "more than half of them belong to P_dyn" meaningful, and the released tie rule) or "dynamic" only
    # [ours reading of paper §III-B; released]
    vote_targets: Literal["all", "dynamic"] = bounded("all", choice("all", "dynamic"))
    # every nearest-neighbour query of the pipeline: "kdtree" (scipy; the fastest on library scenes);
    # "grid" a compiled voxel grid, bit-identical to brute force; brute force = the reference path
    neighbours: Literal["grid", "kdtree", "brute_force"] = bounded(
        "kdtree", choice("grid", "kdtree", "brute_force")
    )
    # KD-tree query threads of the neighbour queries (association, noise filter, reassignment, Chamfer);
    # each query is answered alone, so results do not depend on it; 2 gave no speed-up on the shared
    # 2-core machine (docs/dogflow-configs.md, Speed) [ours]
    workers: int = bounded(1, integer(1, 256))
    # the points whose farthest range is r_max when range_max_m is None: "scan" every lidar point;
    # "non_ground" [released] the non-ground points outside the ego box (what its association sees)
    range_max_points: Literal["scan", "non_ground"] = bounded("scan", choice("scan", "non_ground"))
    # radar points the low-intensity noise filter looks for: "dynamic" [paper §III-B: associations are to
    # P_dyn]; "all" [released clustering: any radar point keeps a low-intensity point]
    noise_targets: Literal["dynamic", "all"] = bounded("dynamic", choice("dynamic", "all"))


@dataclass(frozen=True, kw_only=True)
class LidarClusteringConfig:
    """Stages 7-9: intensity split, HDBSCAN, low-intensity reassignment."""

    intensity_threshold: float = bounded(0.008, real(0, 1))  # δ_intensity [paper §Implementation Details]
    min_cluster_size: int = bounded(5, integer(2, 100_000))  # HDBSCAN [released]; the paper gives none
    # HDBSCAN default (= min_cluster_size) [released]
    min_samples: int | None = bounded(None, integer(1, 100_000, optional=True))
    cluster_selection_epsilon_m: float = bounded(0.9, real(0, 100, unit="m"))  # [released]
    use_intensity_feature: bool = bounded(False, flag())  # [paper] x, y, z; [released] x, y, z and intensity
    # δ_neighbor [paper]; [released] 0.5 squared -> 0.7071 m
    reassign_max_m: float = bounded(0.5, real(0, 100, unit="m"))
    # "all": HDBSCAN on every clustering input point, exactly as the method [paper, released]; "relevant":
    # only near seeds (a faster approximation, opt-in: it changes a few labels, see docs/dogflow-configs.md)
    scope: Literal["relevant", "all"] = bounded("all", choice("relevant", "all"))
    # HDBSCAN's cluster extraction after the spanning tree (`spanning_tree`): "compiled" (numba, the package's
    # labels bit for bit, dogflow/stages/hdbscan_tree.py) or "package" (hdbscan.HDBSCAN.fit_predict, the
    # reference) [ours]
    extraction: Literal["compiled", "package"] = bounded("compiled", choice("compiled", "package"))
    # HDBSCAN's minimum spanning tree of the mutual-reachability graph: "exact" (the tree of the definition
    # [Campello et al. 2013], the package's approx_min_span_tree=False) or "approximate" (the package's
    # default approx_min_span_tree=True, which the released code uses [released]); either compiled, the
    # package's tree bit for bit (dogflow/stages/hdbscan_boruvka.py, its USE_COMPILED off: the package's)
    spanning_tree: Literal["approximate", "exact"] = bounded("exact", choice("approximate", "exact"))
    # groups = components of occupied voxels of this size, 26-connected: any two points closer than this
    # share a group; must exceed cluster_selection_epsilon_m [ours]
    group_linkage_m: float = bounded(2.0, real("cluster_selection_epsilon_m", 100, lo_open=True, unit="m"))
    # ... and of those only the points within this distance of a seed (bounds the work when the static
    # world is one connected group; a cut group is the one approximation of this path) [ours]
    reach_m: float = bounded(8.0, real(0, 1000, lo_open=True, unit="m"))
    # when the seeded groups hold more than this share of the input, cluster everything (exact, slow);
    # 1.0 = never: on a highway the static world is one group holding a seed, so 0.5 means "always" [ours]
    full_fraction: float = bounded(1.0, real(0, 1))


@dataclass(frozen=True, kw_only=True)
class PropagationConfig:
    """Stages 10-12: majority vote, Chamfer disambiguation, flow assembly."""

    # a cluster is dynamic when more than this fraction is dynamic [paper Alg. 1]
    dynamic_fraction: float = bounded(0.5, real(0, 1, hi_open=True))
    # velocity candidates of a dynamic cluster: the velocities of its associated dynamic radar points
    # [paper Alg. 1]; with `candidates_include_static` also the zero vector of associated static ones
    # [released]
    candidates_include_static: bool = bounded(False, flag())
    # sum of squared one-way NN distances [released]; paper: "Chamfer distance"
    chamfer_squared: bool = bounded(True, flag())
    # "rigid": flow = M (p + v Δt) - p (OpenSceneFlow convention, exact); "additive": ego flow + v Δt
    # [ours]; [released] additive
    flow_compose: Literal["rigid", "additive"] = bounded("rigid", choice("rigid", "additive"))


@dataclass(frozen=True, kw_only=True)
class DoGFlowConfig:
    """The whole method. `name` labels outputs; it does not change behaviour."""

    name: str = bounded("paper", text(64))
    radar: RadarConfig = field(default_factory=RadarConfig)
    ccl: CCLConfig = field(default_factory=CCLConfig)
    velocity: VelocityConfig = field(default_factory=VelocityConfig)
    ground: GroundConfig = field(default_factory=GroundConfig)
    association: AssociationConfig = field(default_factory=AssociationConfig)
    lidar: LidarClusteringConfig = field(default_factory=LidarClusteringConfig)
    propagation: PropagationConfig = field(default_factory=PropagationConfig)

    def __post_init__(self) -> None:
        validate(self, "dogflow")  # every field's bounds, before any native code (linefit) sees a value

    def as_reference(self) -> DoGFlowConfig:
        """The same method on the faithful straightforward path (per-cluster lsq_linear, HDBSCAN on every
        non-ground point with the `hdbscan` package's own fit, brute-force neighbours): the benchmark's
        reference."""
        return replace(
            self,
            velocity=replace(self.velocity, solver="per_cluster"),
            association=replace(self.association, neighbours="brute_force"),
            lidar=replace(self.lidar, scope="all", extraction="package"),
        )


def paper() -> DoGFlowConfig:
    """The method as written (paper §III, Alg. 1, §Implementation Details): Eq. 1 with the ego velocity
    v_ego of the reference point, the fused position's line of sight, one pose change per pair, the flow
    F_ego + v Δt and the plain (not squared) one-way Chamfer distance. Where the text is silent or
    contradicts itself, the reading is listed in docs/dogflow-configs.md."""
    return DoGFlowConfig(
        name="paper",
        radar=RadarConfig(compensation="ego_velocity", scan_time_geometry=False, twist_interpolation=False),
        propagation=PropagationConfig(chamfer_squared=False, flow_compose="additive"),
    )


def corrected() -> DoGFlowConfig:
    """`paper` with the kinematics made exact: the sensor's own velocity v + ω × r (a turning truck's corner
    radars), the line of sight at each radar's scan time (the 20 Hz radars' offset to the lidar frame; taken
    from the file when its radar transforms are per sweep), the ego twist interpolated to that time (an
    accelerating ego) and the rigid flow composition M (p + v Δt) - p."""
    return DoGFlowConfig(
        name="corrected",
        radar=RadarConfig(compensation="rigid", scan_time_geometry=True, twist_interpolation=True),
        propagation=PropagationConfig(chamfer_squared=False, flow_compose="rigid"),
    )


def released() -> DoGFlowConfig:
    """What the released code computes, switch by switch (see docs/dogflow-configs.md), in SI units: its
    per-frame radar values are per 10 Hz frame (0.05 m/frame = 0.5 m/s)."""
    return DoGFlowConfig(
        name="released",
        radar=RadarConfig(
            compensation="translation_next",
            dynamic_test="any_component",
            dynamic_threshold_mps=0.5,
            scan_time_geometry=False,
            twist_interpolation=False,
            vrel_use="vector",
        ),
        ccl=CCLConfig(velocity_feature="raw_vrel", drop_first_cluster=True),
        velocity=VelocityConfig(max_speed_mps=40.0, rhs="median_ratio", frame_s=0.1),
        ground=GroundConfig(r_min_m=0.1, line_search_angle_rad=2.0),
        association=AssociationConfig(
            range_max_m=None,
            squared=True,
            noise_max_m=3.0,
            range_max_points="non_ground",
            noise_targets="all",
        ),
        lidar=LidarClusteringConfig(
            use_intensity_feature=True, reassign_max_m=math.sqrt(0.5), spanning_tree="approximate"
        ),
        propagation=PropagationConfig(candidates_include_static=True, flow_compose="additive"),
    )


PRESETS = {"paper": paper, "corrected": corrected, "released": released}


def preset(name: str) -> DoGFlowConfig:
    """A named preset: 'paper', 'corrected' or 'released'."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise InputError(f"unknown preset {name!r}; allowed: {', '.join(sorted(PRESETS))}") from None
