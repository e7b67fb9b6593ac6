"""DoGFlow radar-guided lidar scene flow, its data contract and its evaluation.

Imports neither `sim` nor `scenarios`: it runs on real data with no simulator in the loop.
"""

from dogflow.errors import InputError
from dogflow.frame import Frame, FramePair, LidarScan, LidarTruth, RadarScan, RadarTruth

__version__ = "0.1.0"

__all__ = [
    "Frame",
    "FramePair",
    "InputError",
    "LidarScan",
    "LidarTruth",
    "RadarScan",
    "RadarTruth",
    "__version__",
]
