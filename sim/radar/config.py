"""The one configuration of the 4D imaging radar model: every parameter, its unit and its source.

Sources named in the defaults:
- [ARS548]  Continental ARS548 RDI datasheet figures collected in `shared/reference/sensors-and-weather.md`:
  76-77 GHz, 20 Hz, 300 m, range resolution 0.22 m, azimuth FoV +-60 deg with 1.2 deg resolution at boresight
  (1.68 deg at +-45 deg), elevation FoV +-14 deg below 140 m and +-4 deg at 300 m, elevation resolution
  2.3 deg, at most 800 detections per frame (243 / 523 / 800 min / mean / max).
- [FMCW]    textbook FMCW / TDM-MIMO relations: range resolution c / (2 B), Doppler resolution
  lambda / (2 T_frame) with T_frame = N_chirps N_tx T_c, unambiguous velocity +-lambda / (4 T_c N_tx).
- [RADEQ]   monostatic radar equation SNR = P_t G_t G_r lambda^2 sigma E / ((4 pi)^3 R^4 k T0 F L)
  with the coherent energy time E = N_chirps N_tx T_c and the receive-array gain N_rx.
- [CFAR]    cell-averaging CFAR with N reference cells: threshold multiplier N (P_fa^(-1/N) - 1);
  Swerling fluctuation models (case 0 steady, 1 and 3 chi-square with 2 and 4 degrees of freedom).
- [BARTON]  angle / range / Doppler accuracy of a peak estimate sigma = resolution / (k sqrt(2 SNR)),
  k ~ 1.6 (Barton, "Radar System Analysis and Modeling"), with a calibration floor.
- [ULABY]   Lambert's law for surface backscatter sigma0 = gamma cos^2(theta) (Ulaby, Moore & Fung).
- [KRAUS]   Kraus et al. ITSC 2020, Kopp et al. ITSC 2021 / ICRA 2023: ghosts from guardrails, walls,
  the road, ego <-> target double bounce and vehicle underbodies.
- [ASSUMED] no public figure exists (the ARS548 does not publish its waveform or link budget); the value is
  a plausible choice, stated as such, and a parameter so sweeps can vary it.

Sweeps use `dataclasses.replace`; every field is validated on construction and a bad value raises one
`dogflow.errors.InputError` naming the field and its allowed range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from dogflow.errors import InputError
from sim.materials import RadarClass

SPEED_OF_LIGHT_MPS = 299_792_458.0
BOLTZMANN_J_PER_K = 1.380649e-23
SWERLING_CASES = (0, 1, 3)


def _check_range(
    owner: str, name: str, value: float, lo: float, hi: float, lo_open: bool = False, hi_open: bool = False
) -> None:
    """Raise InputError unless lo <= value <= hi (open ends where asked) and value is finite-or-allowed."""
    ok = isinstance(value, int | float) and not math.isnan(value)
    if ok:
        ok = (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi)
    if not ok:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        raise InputError(f"{owner}.{name} = {value!r}; allowed range {left}{lo:g}, {hi:g}{right}")


def default_fan_elevations_deg() -> tuple[float, ...]:
    """Elevations of the ray fan, deg (31 rows): 0.25 deg steps within +-1 deg, 0.5 deg to +-3 deg, 1 deg to
    +-6 deg, 2 deg to +-14 deg.

    Far targets lie within a degree of the horizon (a 1.5 m tall car spans 0.43 deg at 200 m; a guardrail
    beam 0.3 m tall spans 0.6 deg at 30 m), so the fan is densest there (9 rays per 2.3 deg elevation cell);
    steeper rays only reach the near field (the road within 10 m, tall vehicles alongside), where 1-2 deg
    steps still sample every elevation cell.
    """
    fine = np.arange(-1.0, 1.0 + 1e-9, 0.25)
    dense = np.array([1.5, 2.0, 2.5, 3.0])
    medium = np.array([4.0, 5.0, 6.0])
    sparse = np.array([8.0, 10.0, 12.0, 14.0])
    upper = np.concatenate([dense, medium, sparse])
    rows = np.concatenate([-upper[::-1], fine, upper])
    return tuple(float(e) for e in rows)


@dataclass(frozen=True, kw_only=True)
class ScatteringModel:
    """Per-patch radar backscatter of one radar class, per unit projected area (m^2 / m^2).

    sigma_patch = A_proj * gamma * cos(theta)^cos_exponent * (1 + glint * exp(-(theta / glint_width)^2))

    with A_proj = R^2 dOmega the patch area projected on the ray (the ray's solid angle at range R) and theta
    the incidence angle. cos_exponent 1 is Lambert's law sigma0 = gamma cos^2(theta) per surface area [ULABY];
    0 an incidence-independent (rough, volumetric) scatterer; the glint term is the specular flash of flat
    panels seen near normal incidence.
    """

    gamma_db: float
    cos_exponent: float = 1.0
    glint_db: float = -math.inf  # peak specular excess (linear glint = 10^(glint_db/10)); -inf: none
    glint_width_deg: float = 5.0

    def validate(self, owner: str) -> None:
        _check_range(owner, "gamma_db", self.gamma_db, -80.0, 30.0)
        _check_range(owner, "cos_exponent", self.cos_exponent, 0.0, 8.0)
        if self.glint_db != -math.inf:
            _check_range(owner, "glint_db", self.glint_db, -40.0, 40.0)
        _check_range(owner, "glint_width_deg", self.glint_width_deg, 0.0, 90.0, lo_open=True)


@dataclass(frozen=True, kw_only=True)
class MultipathConfig:
    """Ghosts and interference [KRAUS]. Probabilities are per scan and source instance (per reflector plane
    for image ghosts): whether the specular condition holds for that object in that scan. Losses are power
    losses in dB: per bounce off a plane (a double bounce via a plane crosses it twice), relative to the
    direct return for the ego <-> target double bounce and the underbody path.
    """

    ground_probability: float = 0.3  # [ASSUMED] road images are common but fade with road roughness
    ground_loss_db: float = 6.0  # [ASSUMED] asphalt at grazing incidence, |Gamma|^2 ~ 0.25 per bounce
    wall_probability: float = 0.5  # [ASSUMED] walls / guardrails produce persistent ghosts [KRAUS]
    wall_loss_db: float = 4.0  # [ASSUMED] concrete, per bounce
    guardrail_loss_db: float = 2.0  # [ASSUMED] galvanised steel is a good mirror, per bounce
    double_bounce_probability: float = 0.3  # [ASSUMED]
    double_bounce_loss_db: float = (
        20.0  # [ASSUMED] relative to the direct return (ego front reflectivity, 2R)
    )
    double_bounce_max_incidence_deg: float = 15.0  # surfaces facing the sensor re-radiate back to the ego
    underbody_probability: float = 0.2  # [ASSUMED]
    underbody_loss_db: float = 12.0  # [ASSUMED] relative to the direct return
    underbody_max_height_m: float = 0.8  # hits below this height can feed the gap under the body
    underbody_extra_range_m: tuple[float, float] = (1.0, 4.0)  # apparent range beyond the hit, uniform
    interference_probability: float = 0.04  # [ASSUMED] per direct detection on a moving or static actor
    interference_weight: tuple[float, float] = (0.3, 1.0)  # pull of the Doppler towards the multipath path

    def validate(self, owner: str) -> None:
        for name in (
            "ground_probability",
            "wall_probability",
            "double_bounce_probability",
            "underbody_probability",
            "interference_probability",
        ):
            _check_range(owner, name, getattr(self, name), 0.0, 1.0)
        for name in ("ground_loss_db", "wall_loss_db", "guardrail_loss_db"):
            _check_range(owner, name, getattr(self, name), 0.0, 60.0)
        _check_range(owner, "double_bounce_loss_db", self.double_bounce_loss_db, 0.0, 80.0)
        _check_range(owner, "underbody_loss_db", self.underbody_loss_db, 0.0, 80.0)
        _check_range(
            owner, "double_bounce_max_incidence_deg", self.double_bounce_max_incidence_deg, 0.0, 90.0
        )
        _check_range(owner, "underbody_max_height_m", self.underbody_max_height_m, 0.0, 5.0)
        lo, hi = self.underbody_extra_range_m
        _check_range(owner, "underbody_extra_range_m[0]", lo, 0.0, 50.0)
        _check_range(owner, "underbody_extra_range_m[1]", hi, lo, 50.0)
        wlo, whi = self.interference_weight
        _check_range(owner, "interference_weight[0]", wlo, 0.0, 1.0)
        _check_range(owner, "interference_weight[1]", whi, wlo, 1.0)

    @staticmethod
    def off() -> MultipathConfig:
        """No ghosts and no interference."""
        return MultipathConfig(
            ground_probability=0.0,
            wall_probability=0.0,
            double_bounce_probability=0.0,
            underbody_probability=0.0,
            interference_probability=0.0,
        )


@dataclass(frozen=True, kw_only=True)
class RadarConfig:
    """ARS548-class 4D imaging radar. Angles in degrees in the sensor frame (x boresight, y left, z up)."""

    # --- geometry and resolution [ARS548] -------------------------------------------------------------
    carrier_frequency_hz: float = 76.5e9  # [ARS548] 76-77 GHz band centre
    max_range_m: float = 300.0  # [ARS548]
    min_range_m: float = 0.5  # [ASSUMED] TX->RX leakage and range-FFT DC removal blind the first bins
    range_resolution_m: float = 0.22  # [ARS548]; bandwidth c / (2 dR) = 681 MHz [FMCW]
    azimuth_fov_deg: float = 60.0  # [ARS548] +-60 deg
    azimuth_resolution_deg: float = 1.2  # [ARS548] at boresight; cells uniform in sin(az): 1.70 deg at 45 deg
    elevation_fov_deg: float = 14.0  # [ARS548] +-14 deg up to `elevation_fov_near_range_m`
    elevation_fov_far_deg: float = 4.0  # [ARS548] +-4 deg at max range (linear in between)
    elevation_fov_near_range_m: float = 140.0  # [ARS548]
    elevation_resolution_deg: float = 2.3  # [ARS548]
    blind_sectors_deg: tuple[tuple[float, float], ...] = ()  # azimuth intervals (lo, hi) with no detection
    # --- waveform [FMCW], values [ASSUMED]: v_max = 44.5 m/s (oncoming highway traffic aliases, as
    #     TruckScenes users report), dv = 0.174 m/s ---------------------------------------------------------
    chirp_period_s: float = 11e-6
    chirps_per_frame: int = 512
    tx_antennas: int = 2
    rx_antennas: int = 4
    doppler_resolution_override_mps: float | None = None  # replaces lambda / (2 N N_tx T_c)
    unambiguous_velocity_override_mps: float | None = None  # replaces lambda / (4 T_c N_tx); interval +-v
    # --- link budget [RADEQ], values [ASSUMED] so that a 10 dBsm car at 300 m is detected with P_d ~ 0.5 --
    tx_power_dbm: float = 12.0  # typical 77 GHz MMIC output per channel
    tx_gain_dbi: float = 14.0  # wide-FoV (+-60 deg) patch array
    rx_gain_dbi: float = 14.0
    noise_figure_db: float = 12.0
    system_loss_db: float = 5.0  # radome / bumper, windowing, straddle
    noise_temperature_k: float = 290.0  # IEEE standard reference temperature T0
    if_highpass_corner_m: float = 10.0  # [ASSUMED] IF high-pass corner, as a range (beat frequency ~ R)
    if_highpass_order: int = 2  # 40 dB/decade: flattens the R^-4 law below the corner (near-range clutter)
    azimuth_loss_at_edge_db: float = 12.0  # [ASSUMED] two-way pattern loss at +-fov, quadratic in angle
    elevation_loss_at_edge_db: float = 3.0  # [ASSUMED] at +-elevation_fov_deg, quadratic in angle
    # --- detection [CFAR] --------------------------------------------------------------------------------
    false_alarm_probability: float = 1e-5  # [ASSUMED] per range-Doppler cell: ~7 noise detections per scan
    cfar_reference_cells: int = 16  # [ASSUMED] typical CA-CFAR window
    swerling_case: int = 1  # [CFAR] extended targets of many scatterers: exponential power per scan
    false_alarms: bool = True  # emit CFAR false alarms (noise detections)
    peak_search: bool = True  # report only local maxima over +-1 cell in range, azimuth and Doppler
    max_detections: int = 800  # [ARS548] per scan; the strongest are kept
    prune_snr_db: float = 0.0  # scatterers below this mean SNR are dropped before merging (a cell of mean
    #   SNR 0 dB has P_d ~ 1e-3; measured on the highway scene: < 1 % fewer detections than at -10 dB)
    # --- measurement accuracy [BARTON] ---------------------------------------------------------------------
    noise_scale: float = 1.0  # 0 switches all measurement noise off (oracle tests)
    accuracy_k: float = 1.6
    accuracy_floor: float = 0.02  # fraction of a resolution cell left at high SNR (calibration residual)
    # --- scattering by radar class [ULABY]; gamma chosen so whole-object RCS matches published values:
    #     car ~10-17 dBsm, pedestrian ~ -8 dBsm, cyclist ~ -3 dBsm; road sigma0 ~ -35 dB at 10 deg grazing --
    vehicle: ScatteringModel = field(
        default_factory=lambda: ScatteringModel(gamma_db=5.0, glint_db=8.0, glint_width_deg=8.0)
    )
    pedestrian: ScatteringModel = field(
        default_factory=lambda: ScatteringModel(gamma_db=-5.0, cos_exponent=0.0)
    )
    cyclist: ScatteringModel = field(
        default_factory=lambda: ScatteringModel(
            gamma_db=-3.0, cos_exponent=0.5, glint_db=3.0, glint_width_deg=15.0
        )
    )
    metal_flat: ScatteringModel = field(
        default_factory=lambda: ScatteringModel(
            gamma_db=0.0, cos_exponent=0.5, glint_db=20.0, glint_width_deg=3.0
        )
    )
    concrete: ScatteringModel = field(
        default_factory=lambda: ScatteringModel(gamma_db=-10.0, glint_db=15.0, glint_width_deg=3.0)
    )
    road: ScatteringModel = field(default_factory=lambda: ScatteringModel(gamma_db=-20.0))
    # --- ray fan ----------------------------------------------------------------------------------
    fan_azimuth_step_deg: float = 0.6  # half an azimuth cell at boresight (2 rays / cell), more off boresight
    fan_elevations_deg: tuple[float, ...] = field(default_factory=default_fan_elevations_deg)
    range_spread_max_subscatterers: int = 4  # a ray's surface patch is split along range into <= this many
    range_spread_max_m: float = 10.0  # longest range extent of one patch that is spread
    # --- multipath --------------------------------------------------------------------------------
    multipath: MultipathConfig = field(default_factory=MultipathConfig)

    def __post_init__(self) -> None:
        o = "radar"
        _check_range(o, "carrier_frequency_hz", self.carrier_frequency_hz, 1e9, 300e9)
        _check_range(o, "max_range_m", self.max_range_m, 1.0, 2000.0)
        _check_range(o, "min_range_m", self.min_range_m, 0.0, self.max_range_m, hi_open=True)
        _check_range(o, "range_resolution_m", self.range_resolution_m, 0.01, 10.0)
        _check_range(o, "azimuth_fov_deg", self.azimuth_fov_deg, 0.0, 89.0, lo_open=True)
        _check_range(o, "azimuth_resolution_deg", self.azimuth_resolution_deg, 0.05, 30.0)
        _check_range(o, "elevation_fov_deg", self.elevation_fov_deg, 0.0, 60.0, lo_open=True)
        _check_range(o, "elevation_fov_far_deg", self.elevation_fov_far_deg, 0.0, self.elevation_fov_deg)
        _check_range(o, "elevation_fov_near_range_m", self.elevation_fov_near_range_m, 0.0, self.max_range_m)
        _check_range(o, "elevation_resolution_deg", self.elevation_resolution_deg, 0.05, 30.0)
        for i, sector in enumerate(self.blind_sectors_deg):
            if len(sector) != 2:
                raise InputError(f"{o}.blind_sectors_deg[{i}] = {sector!r}; allowed: a pair (lo, hi) in deg")
            _check_range(o, f"blind_sectors_deg[{i}][0]", sector[0], -180.0, 180.0)
            _check_range(o, f"blind_sectors_deg[{i}][1]", sector[1], sector[0], 180.0)
        _check_range(o, "chirp_period_s", self.chirp_period_s, 1e-7, 1e-3)
        for name, hi in (("chirps_per_frame", 65536), ("tx_antennas", 64), ("rx_antennas", 256)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= hi:
                raise InputError(f"{o}.{name} = {value!r}; allowed: an integer in [1, {hi}]")
        if self.doppler_resolution_override_mps is not None:
            _check_range(
                o,
                "doppler_resolution_override_mps",
                self.doppler_resolution_override_mps,
                0.0,
                10.0,
                lo_open=True,
            )
        if self.unambiguous_velocity_override_mps is not None:
            _check_range(
                o,
                "unambiguous_velocity_override_mps",
                self.unambiguous_velocity_override_mps,
                0.0,
                1000.0,
                lo_open=True,
            )
        if self.doppler_resolution_mps > 2 * self.v_max_mps + 1e-12:
            raise InputError(
                f"{o}.doppler_resolution_override_mps = {self.doppler_resolution_mps:g}; allowed range "
                f"(0, {2 * self.v_max_mps:g}] (at most the unambiguous interval 2 v_max)"
            )
        if self.doppler_bins > 100_000:
            raise InputError(
                f"{o}.doppler_resolution_override_mps = {self.doppler_resolution_mps:g}: "
                f"2 v_max / dv = {self.doppler_bins} Doppler cells; allowed at most 100000"
            )
        for name in ("tx_power_dbm", "tx_gain_dbi", "rx_gain_dbi"):
            _check_range(o, name, getattr(self, name), -30.0, 60.0)
        _check_range(o, "noise_figure_db", self.noise_figure_db, 0.0, 40.0)
        _check_range(o, "system_loss_db", self.system_loss_db, 0.0, 40.0)
        _check_range(o, "noise_temperature_k", self.noise_temperature_k, 1.0, 1e4)
        _check_range(o, "if_highpass_corner_m", self.if_highpass_corner_m, 0.0, self.max_range_m)
        if self.if_highpass_order not in (0, 1, 2, 3, 4):
            raise InputError(f"{o}.if_highpass_order = {self.if_highpass_order!r}; allowed: 0, 1, 2, 3 or 4")
        _check_range(o, "azimuth_loss_at_edge_db", self.azimuth_loss_at_edge_db, 0.0, 60.0)
        _check_range(o, "elevation_loss_at_edge_db", self.elevation_loss_at_edge_db, 0.0, 60.0)
        _check_range(o, "false_alarm_probability", self.false_alarm_probability, 0.0, 0.1, lo_open=True)
        if not isinstance(self.cfar_reference_cells, int) or not 1 <= self.cfar_reference_cells <= 1024:
            raise InputError(
                f"{o}.cfar_reference_cells = {self.cfar_reference_cells!r}; allowed: an integer in [1, 1024]"
            )
        if self.swerling_case not in SWERLING_CASES:
            raise InputError(f"{o}.swerling_case = {self.swerling_case!r}; allowed: one of {SWERLING_CASES}")
        if not isinstance(self.max_detections, int) or not 0 <= self.max_detections <= 100_000:
            raise InputError(
                f"{o}.max_detections = {self.max_detections!r}; allowed: an integer in [0, 100000]"
            )
        _check_range(o, "prune_snr_db", self.prune_snr_db, -60.0, 20.0)
        _check_range(o, "noise_scale", self.noise_scale, 0.0, 100.0)
        _check_range(o, "accuracy_k", self.accuracy_k, 0.1, 10.0)
        _check_range(o, "accuracy_floor", self.accuracy_floor, 0.0, 1.0)
        for cls in ("vehicle", "pedestrian", "cyclist", "metal_flat", "concrete", "road"):
            getattr(self, cls).validate(f"{o}.{cls}")
        _check_range(o, "fan_azimuth_step_deg", self.fan_azimuth_step_deg, 0.01, 10.0)
        rows = np.asarray(self.fan_elevations_deg, dtype=float)
        if rows.ndim != 1 or len(rows) < 1 or not np.isfinite(rows).all() or np.any(np.diff(rows) <= 0):
            raise InputError(
                f"{o}.fan_elevations_deg = {self.fan_elevations_deg!r}; allowed: >= 1 strictly increasing "
                "finite elevations (deg)"
            )
        if rows[0] < -89.0 or rows[-1] > 89.0:
            raise InputError(f"{o}.fan_elevations_deg: allowed range [-89, 89] deg")
        s = self.range_spread_max_subscatterers
        if not isinstance(s, int) or not 1 <= s <= 64:
            raise InputError(f"{o}.range_spread_max_subscatterers = {s!r}; allowed: an integer in [1, 64]")
        _check_range(o, "range_spread_max_m", self.range_spread_max_m, 0.0, 100.0)
        self.multipath.validate(f"{o}.multipath")

    # --- derived values ---------------------------------------------------------------------------
    @property
    def wavelength_m(self) -> float:
        return SPEED_OF_LIGHT_MPS / self.carrier_frequency_hz

    @property
    def bandwidth_hz(self) -> float:
        """Sweep bandwidth c / (2 dR) [FMCW]."""
        return SPEED_OF_LIGHT_MPS / (2.0 * self.range_resolution_m)

    @property
    def coherent_time_s(self) -> float:
        """Coherent processing interval N_chirps N_tx T_c (TDM-MIMO) [FMCW]."""
        return self.chirps_per_frame * self.tx_antennas * self.chirp_period_s

    @property
    def v_max_mps(self) -> float:
        """Unambiguous radial velocity: measured values lie in [-v_max, v_max)."""
        if self.unambiguous_velocity_override_mps is not None:
            return self.unambiguous_velocity_override_mps
        return self.wavelength_m / (4.0 * self.chirp_period_s * self.tx_antennas)

    @property
    def doppler_resolution_mps(self) -> float:
        """Doppler cell width dv (the override, else lambda / (2 T_frame)) [FMCW]."""
        if self.doppler_resolution_override_mps is not None:
            return self.doppler_resolution_override_mps
        return self.wavelength_m / (2.0 * self.coherent_time_s)

    @property
    def doppler_bins(self) -> int:
        return max(1, math.ceil(2.0 * self.v_max_mps / self.doppler_resolution_mps - 1e-9))

    @property
    def range_bins(self) -> int:
        return math.ceil(self.max_range_m / self.range_resolution_m)

    @property
    def cfar_threshold_factor(self) -> float:
        """T with detection when P > T * (sum of N reference-cell powers): T = P_fa^(-1/N) - 1 [CFAR].

        Relative to the mean noise estimate the multiplier is N * T, the reference's N (P_fa^(-1/N) - 1).
        """
        n = self.cfar_reference_cells
        return float(self.false_alarm_probability ** (-1.0 / n) - 1.0)

    @property
    def snr_per_m2_at_1m(self) -> float:
        """Mean SNR (linear) of a 1 m^2 target at 1 m on boresight, clear air [RADEQ]."""
        lam = self.wavelength_m
        db = self.tx_power_dbm - 30.0 + self.tx_gain_dbi + self.rx_gain_dbi - self.noise_figure_db
        db -= self.system_loss_db
        num = 10.0 ** (db / 10.0) * lam**2 * self.coherent_time_s * self.rx_antennas
        den = (4.0 * math.pi) ** 3 * BOLTZMANN_J_PER_K * self.noise_temperature_k
        return num / den

    def snr_db(self, rcs_dbsm: float, range_m: float) -> float:
        """Mean boresight SNR (dB) of a target of `rcs_dbsm` at `range_m` in clear air [RADEQ]."""
        return 10.0 * math.log10(self.snr_per_m2_at_1m) + rcs_dbsm - 40.0 * math.log10(range_m)

    def scattering(self, radar_class: RadarClass) -> ScatteringModel | None:
        """Scattering model of a radar class (None: the class does not scatter)."""
        return {
            RadarClass.VEHICLE: self.vehicle,
            RadarClass.PEDESTRIAN: self.pedestrian,
            RadarClass.CYCLIST: self.cyclist,
            RadarClass.METAL_FLAT: self.metal_flat,
            RadarClass.CONCRETE: self.concrete,
            RadarClass.ROAD: self.road,
        }.get(radar_class)


def describe(config: RadarConfig) -> dict[str, object]:
    """Flat dict of every field and the main derived values (for run folders and reports)."""
    out: dict[str, object] = {f.name: getattr(config, f.name) for f in fields(config)}
    out |= {
        "wavelength_m": config.wavelength_m,
        "v_max_mps": config.v_max_mps,
        "doppler_resolution_mps": config.doppler_resolution_mps,
        "coherent_time_s": config.coherent_time_s,
        "bandwidth_hz": config.bandwidth_hz,
        "cfar_threshold_factor": config.cfar_threshold_factor,
    }
    return out
