"""Argoverse 2 category indices (`flow_category_indices`) and the TruckScenes -> AV2 mapping.

Index 0 (NONE) is background; 1..30 are foreground (three-way EPE splits on this).
"""

from __future__ import annotations

from enum import IntEnum


class AV2(IntEnum):
    NONE = 0
    ANIMAL = 1
    ARTICULATED_BUS = 2
    BICYCLE = 3
    BICYCLIST = 4
    BOLLARD = 5
    BOX_TRUCK = 6
    BUS = 7
    CONSTRUCTION_BARREL = 8
    CONSTRUCTION_CONE = 9
    DOG = 10
    LARGE_VEHICLE = 11
    MESSAGE_BOARD_TRAILER = 12
    MOBILE_PEDESTRIAN_CROSSING_SIGN = 13
    MOTORCYCLE = 14
    MOTORCYCLIST = 15
    OFFICIAL_SIGNALER = 16
    PEDESTRIAN = 17
    RAILED_VEHICLE = 18
    REGULAR_VEHICLE = 19
    SCHOOL_BUS = 20
    SIGN = 21
    STOP_SIGN = 22
    STROLLER = 23
    TRAFFIC_LIGHT_TRAILER = 24
    TRUCK = 25
    TRUCK_CAB = 26
    VEHICULAR_TRAILER = 27
    WHEELCHAIR = 28
    WHEELED_DEVICE = 29
    WHEELED_RIDER = 30


def category_index(name: str) -> int:
    """AV2 index of a category name (case-insensitive); KeyError lists the allowed names."""
    try:
        return int(AV2[name.upper()])
    except KeyError:
        raise KeyError(f"unknown AV2 category {name!r}; allowed: {', '.join(c.name for c in AV2)}") from None


TRUCKSCENES_TO_AV2: dict[str, AV2] = {
    "vehicle.car": AV2.REGULAR_VEHICLE,
    "vehicle.truck": AV2.TRUCK,
    "vehicle.trailer": AV2.VEHICULAR_TRAILER,
    "vehicle.bus.bendy": AV2.ARTICULATED_BUS,
    "vehicle.bus.rigid": AV2.BUS,
    "vehicle.construction": AV2.LARGE_VEHICLE,
    "vehicle.emergency.ambulance": AV2.LARGE_VEHICLE,
    "vehicle.emergency.police": AV2.REGULAR_VEHICLE,
    "vehicle.motorcycle": AV2.MOTORCYCLE,
    "vehicle.bicycle": AV2.BICYCLE,
    "human.pedestrian.adult": AV2.PEDESTRIAN,
    "human.pedestrian.child": AV2.PEDESTRIAN,
    "human.pedestrian.construction_worker": AV2.PEDESTRIAN,
    "human.pedestrian.personal_mobility": AV2.PEDESTRIAN,
    "human.pedestrian.police_officer": AV2.PEDESTRIAN,
    "human.pedestrian.stroller": AV2.STROLLER,
    "human.pedestrian.wheelchair": AV2.WHEELCHAIR,
    "static_object.traffic_sign": AV2.SIGN,
    "movable_object.trafficcone": AV2.CONSTRUCTION_CONE,
}
"""Everything else (animal, barrier, debris, pushable_pullable, bicycle_rack, vehicle.train, vehicle.other,
vehicle.ego_trailer) maps to NONE."""


def truckscenes_to_av2(category_name: str) -> AV2:
    return TRUCKSCENES_TO_AV2.get(category_name, AV2.NONE)
