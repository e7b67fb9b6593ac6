"""4D imaging radar (ARS548 class): ray-cast scatterers, Doppler, resolution cells, CFAR, aliasing, ghosts.

    from sim.radar import RadarConfig, simulate_radars
    radar_scan, radar_truth = simulate_radars(scene, caster, rig, frame_time_s, RadarConfig(), rng_for)

See docs/radar.md for the model, every parameter and its source, and the sign conventions.
"""

from sim.radar.config import MultipathConfig, RadarConfig, ScatteringModel
from sim.radar.simulate import RadarDetections, rig_scans, scan_radar, scan_time_for, simulate_radars

__all__ = [
    "MultipathConfig",
    "RadarConfig",
    "RadarDetections",
    "ScatteringModel",
    "rig_scans",
    "scan_radar",
    "scan_time_for",
    "simulate_radars",
]
