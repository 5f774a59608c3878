"""What the deploy tests feed the estimators: a minimal GPS fix (the `GpsFixLike` fields only) near a fixed origin,
and a walk whose every fix is off by a steady sideways error."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citywalker.deploy.fusion import Sensors
from citywalker.geometry import GeoReference

GEO = GeoReference(40.7306, -73.9866)


@dataclass
class Fix:
    t: float
    lat: float
    lon: float
    accuracy: float | None


def steady_sideways_walk(*estimators, east_error_m: float = 6.0, seconds: float = 60.0) -> list:
    """Walk north from (0, 0) along east = 0 at 1 m/s with exact odometry and compass, 5 Hz, a fix each second
    `east_error_m` east of the truth (accuracy 4.8 m); each estimator's last pose."""
    last: list = [None] * len(estimators)
    for i in range(int(round(seconds * 5)) + 1):
        t = i * 0.2
        lat, lon = GEO.to_latlon(np.array([east_error_m, math.floor(t) * 1.0]))
        s = Sensors(t, Fix(float(math.floor(t)), float(lat), float(lon), 4.8), (0.0, t, 0.0), 0.0)
        last = [e.update(s) for e in estimators]
    return last
