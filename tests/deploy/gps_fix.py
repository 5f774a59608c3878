"""What the deploy tests feed the estimators: a minimal GPS fix (the `GpsFixLike` fields only) near a fixed origin."""

from __future__ import annotations

from dataclasses import dataclass

from citywalker.geometry import GeoReference

GEO = GeoReference(40.7306, -73.9866)


@dataclass
class Fix:
    t: float
    lat: float
    lon: float
    accuracy: float | None
