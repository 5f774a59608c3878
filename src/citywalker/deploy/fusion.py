"""Where the robot is: position (metres east, north) and heading from GPS, odometry, or a Kalman fusion of both.

The paper names large GPS noise as its main limitation: phone fixes wander by several metres, which scrambles the
5-step position history the policy reads. Wheel/leg/visual odometry is smooth but drifts and lives in its own
frame. `FusedEstimator` is a small extended Kalman filter over (east, north, b), where b is the rotation from the
odometry frame to the world (world heading = odometry heading + b):
- predict: each odometry displacement, rotated by b into the world, moves the position; the noise grows with the
  distance travelled (odometry scale error) and b takes a small random walk (odometry heading drift);
- update: a GPS fix corrects (east, north) with σ from its reported accuracy, after a χ² gate that rejects jumps
  (multipath); when the jump persists for several fixes the filter re-anchors at the fix, so a real
  relocation (wheel slip, a kidnapped robot) is not ignored forever;
- update: a compass reading corrects b.
Between fixes the position follows odometry, so the short-term history the policy sees is as smooth as odometry
while the long-term position is anchored by GPS.

A phone's error is not white: most of it drifts slowly (multipath, the atmosphere), and a filter that takes each
fix as independent follows that drift within tens of seconds — the robot then walks the error into the curb strip.
With `FusionConfig.gps_bias_tau_s` > 0 the filter carries the slow part in its state (s = east, north, b, β_east,
β_north; β a first-order Gauss–Markov process with that correlation time holding `gps_bias_share` of a fix's
variance), so odometry, not the drift, decides where the robot is between what the fixes agree on.

`MapMatchedEstimator` (`matched`) is that filter held to the route, as a navigation app snaps its position onto
the road: after each fix a pseudo-measurement says the robot is on the route's walk — its offset across the
route's nearest leg (searched near its last place along the route, so a corner does not jump it onto the next
leg) is 0 with σ `corridor_sigma` metres. Sideways, the estimate then rests on the route and odometry; along the
route, the fixes still place it, and each corner corrects the along-route error of the leg before.

Angles: headings are radians measured from north (world +y) towards east (+x), i.e. the agent-frame convention
(clockwise seen from above); the compass uses the same. Odometry poses are (x, y, heading) in the odometry's own
frame with the same conventions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from citywalker.geometry import GeoReference, heading_from_east_north, polyline_nearest, wrap_angle


@dataclass(frozen=True)
class Pose:
    """The robot's estimated pose at time `t` (seconds; the newest measurement it rests on — the watchdog's
    position age): metres (east, north) in the route's local frame and heading (radians from north towards
    east)."""

    t: float
    east: float
    north: float
    heading: float

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.east, self.north])


class GpsFixLike(Protocol):
    """Any fix with `t` (seconds), `lat`, `lon` (degrees), `accuracy` (metres, ~68 % radius, or None)."""

    t: float
    lat: float
    lon: float
    accuracy: float | None


@dataclass(frozen=True)
class Sensors:
    """One reading of the position sensors at time `t` (seconds, the robot's clock); any part may be missing.

    Attributes:
        gps: the latest fix (may be older than `t`; the estimator uses each fix once).
        odometry: (x, y, heading) metres / radians in the odometry frame.
        compass: radians from north towards east.
    """

    t: float
    gps: GpsFixLike | None = None
    odometry: tuple[float, float, float] | None = None
    compass: float | None = None


def fix_sigma(fix: GpsFixLike, accuracy_to_sigma: float, default_sigma: float, floor: float) -> float:
    """Per-axis standard deviation (m) of a fix: its reported accuracy × `accuracy_to_sigma`, else the default."""
    acc = fix.accuracy
    if acc is None or not math.isfinite(acc) or acc <= 0:
        return default_sigma
    return max(floor, acc * accuracy_to_sigma)


class Estimator(Protocol):
    """Turns sensor readings into poses; returns None until it can place the robot (e.g. before a first fix)."""

    def update(self, sensors: Sensors) -> Pose | None: ...


class _NewFixes:
    """Passes each GPS fix on once, in time order."""

    def __init__(self) -> None:
        self.last_t = -math.inf

    def take(self, fix: GpsFixLike | None) -> GpsFixLike | None:
        if fix is None or fix.t <= self.last_t:
            return None
        self.last_t = fix.t
        return fix


class GpsEstimator:
    """Raw GPS: the latest fix as the position, dated at the fix's time; heading from the compass, else from the
    last fixes ≥ 1 m apart (the reference's way)."""

    def __init__(self, geo: GeoReference, min_track: float = 1.0):
        self.geo, self.min_track = geo, min_track
        self.fixes = _NewFixes()
        self.xy: np.ndarray | None = None
        self.fix_t = 0.0
        self.track_from: np.ndarray | None = None
        self.heading = 0.0

    def update(self, sensors: Sensors) -> Pose | None:
        fix = self.fixes.take(sensors.gps)
        if fix is not None:
            self.xy, self.fix_t = self.geo.to_local(fix.lat, fix.lon), float(fix.t)
            if self.track_from is None:
                self.track_from = self.xy
            elif np.linalg.norm(self.xy - self.track_from) >= self.min_track:
                self.heading = heading_from_east_north(*(self.xy - self.track_from))
                self.track_from = self.xy
        if self.xy is None:
            return None
        heading = sensors.compass if sensors.compass is not None else self.heading
        return Pose(self.fix_t, float(self.xy[0]), float(self.xy[1]), float(heading))


class OdometryEstimator:
    """Dead reckoning: odometry placed in the world once — at `start` (metres east, north, when the robot is
    known to stand there, e.g. at the route's first waypoint) or else at the first GPS fix — and turned by the
    compass, when present."""

    def __init__(self, geo: GeoReference, start: tuple[float, float] | None = None):
        self.geo = geo
        self.start = None if start is None else np.asarray(start, dtype=np.float64)
        self.origin: np.ndarray | None = None  # world xy of the odometry pose at initialisation
        self.odo0: np.ndarray | None = None
        self.b = 0.0

    def update(self, sensors: Sensors) -> Pose | None:
        if sensors.odometry is None:
            raise ValueError("OdometryEstimator: the robot gives no odometry; use the 'gps' estimator")
        ox, oy, oh = sensors.odometry
        if self.origin is None:
            if self.start is not None:
                self.origin = self.start
            elif sensors.gps is None:
                return None
            else:
                self.origin = self.geo.to_local(sensors.gps.lat, sensors.gps.lon)
            self.odo0 = np.array([ox, oy])
            self.b = wrap_angle(sensors.compass - oh) if sensors.compass is not None else 0.0
        d = _rotate(np.array([ox, oy]) - self.odo0, self.b)
        xy = self.origin + d
        return Pose(sensors.t, float(xy[0]), float(xy[1]), float(wrap_angle(oh + self.b)))


def _rotate(d: np.ndarray, b: float) -> np.ndarray:
    """Odometry-frame displacement → world, for a frame whose +y points at world heading b."""
    c, s = math.cos(b), math.sin(b)
    return np.array([d[0] * c + d[1] * s, -d[0] * s + d[1] * c])


@dataclass(frozen=True)
class FusionConfig:
    """Attributes:
    odometry_noise: fraction of the distance travelled, per-axis σ of the odometry position error.
    odometry_floor: metres, per-axis σ added every prediction (slip while turning on the spot).
    bias_drift: radians per √second, random walk of the odometry-to-world rotation.
    accuracy_to_sigma: a fix's accuracy × this = per-axis σ; phones (and the simulator) report the 68 % radius,
        1.515 σ for a 2-D Gaussian (the W3C text says 95 %, i.e. 2.45 σ: set 1 / 2.45 for such receivers).
    default_gps_sigma: metres, σ of a fix that reports no accuracy.
    gps_floor: metres, the smallest σ a fix is trusted with.
    compass_sigma: radians, σ of a compass reading.
    gate: χ² threshold (2 degrees of freedom) above which a fix is treated as an outlier.
    max_rejections: consecutive outliers after which a fix is accepted anyway.
    gps_bias_tau_s: seconds, correlation time of the fixes' slowly drifting error, carried in the state
        (0 = the fixes' errors are independent).
    gps_bias_share: share of a fix's variance that drifts slowly (with `gps_bias_tau_s` > 0); the rest is white.
    """

    odometry_noise: float = 0.03
    odometry_floor: float = 0.01
    bias_drift: float = 0.01
    accuracy_to_sigma: float = 1 / 1.515
    default_gps_sigma: float = 5.0
    gps_floor: float = 0.5
    compass_sigma: float = math.radians(10.0)
    gate: float = 13.8
    max_rejections: int = 5
    gps_bias_tau_s: float = 0.0
    gps_bias_share: float = 0.4

    def __post_init__(self) -> None:
        if self.gps_bias_tau_s < 0 or not 0 < self.gps_bias_share < 1:
            raise ValueError("FusionConfig: gps_bias_tau_s must be ≥ 0 and gps_bias_share in (0, 1)")

    @property
    def biased(self) -> bool:
        """Whether the filter carries the fixes' drifting error in its state."""
        return self.gps_bias_tau_s > 0


class FusedEstimator:
    """Extended Kalman filter over s = (east, north, b), and (β_east, β_north) with a drifting GPS error:
    odometry predicts, GPS and compass correct.

    Starts at the first GPS fix, or at `start` (metres east, north) with σ `start_sigma` when the robot is known
    to stand there (e.g. placed at the route's first waypoint); fixes then refine it like any other.
    """

    def __init__(
        self,
        geo: GeoReference,
        config: FusionConfig | None = None,
        start: tuple[float, float] | None = None,
        start_sigma: float = 0.5,
    ):
        self.geo = geo
        self.config = config or FusionConfig()
        self.start = None if start is None else np.asarray(start, dtype=np.float64)
        self.start_sigma = start_sigma
        self.fixes = _NewFixes()
        self.s: np.ndarray | None = None
        self.n = 5 if self.config.biased else 3
        self.P = np.zeros((self.n, self.n))
        self.fix_var = self.config.default_gps_sigma**2  # variance of the latest fix: sets the drift's size
        self.last_odo: np.ndarray | None = None
        self.last_t: float | None = None
        self.rejections = 0
        self.outliers = 0

    def update(self, sensors: Sensors) -> Pose | None:
        if sensors.odometry is None:
            raise ValueError("FusedEstimator: the robot gives no odometry; use the 'gps' estimator")
        c = self.config
        odo = np.asarray(sensors.odometry, dtype=np.float64)
        fix = self.fixes.take(sensors.gps)
        if self.s is None:
            if fix is None and self.start is None:
                return None
            if sensors.compass is not None:
                b, pb = wrap_angle(sensors.compass - odo[2]), c.compass_sigma**2
            else:
                b, pb = 0.0, math.pi**2
            if fix is not None:
                self.fix_var = fix_sigma(fix, c.accuracy_to_sigma, c.default_gps_sigma, c.gps_floor) ** 2
            drift = [c.gps_bias_share * self.fix_var] * 2 if c.biased else []
            if self.start is not None:
                self.s, sigma = np.array([*self.start, b]), self.start_sigma
            else:
                sigma = math.sqrt(self.fix_var)
                self.s, fix = np.array([*self.geo.to_local(fix.lat, fix.lon), b]), None
            self.s = np.concatenate([self.s, np.zeros(len(drift))])
            self.P = np.diag([sigma**2, sigma**2, pb, *drift])
            self.last_odo, self.last_t = odo, sensors.t
            if fix is not None:
                self._gps(fix)
            return self.pose(sensors.t, odo[2])
        self._predict(odo, sensors.t)
        if fix is not None:
            self._gps(fix)
        if sensors.compass is not None:
            self._compass(sensors.compass, odo[2])
        return self.pose(sensors.t, odo[2])

    def pose(self, t: float, odo_heading: float) -> Pose:
        return Pose(t, float(self.s[0]), float(self.s[1]), float(wrap_angle(odo_heading + self.s[2])))

    def _predict(self, odo: np.ndarray, t: float) -> None:
        c = self.config
        d = _rotate(odo[:2] - self.last_odo[:2], self.s[2])
        dist = float(np.hypot(*(odo[:2] - self.last_odo[:2])))
        dt = max(0.0, t - self.last_t)
        self.last_odo, self.last_t = odo, t
        self.s[:2] += d
        F = np.eye(self.n)
        F[0, 2], F[1, 2] = d[1], -d[0]  # ∂(rotated d)/∂b
        q_pos = (c.odometry_noise * dist) ** 2 + c.odometry_floor**2
        q = [q_pos, q_pos, c.bias_drift**2 * dt]
        if c.biased:  # β decays towards 0 and is renewed, keeping its stationary variance
            phi = math.exp(-dt / c.gps_bias_tau_s)
            F[3, 3] = F[4, 4] = phi
            self.s[3:] *= phi
            q += [c.gps_bias_share * self.fix_var * (1.0 - phi**2)] * 2
        self.P = F @ self.P @ F.T + np.diag(q)

    def _gps(self, fix: GpsFixLike) -> None:
        c = self.config
        sigma = fix_sigma(fix, c.accuracy_to_sigma, c.default_gps_sigma, c.gps_floor)
        self.fix_var = sigma**2
        white = sigma**2 * (1.0 - c.gps_bias_share) if c.biased else sigma**2
        z = self.geo.to_local(fix.lat, fix.lon)
        H = np.zeros((2, self.n))
        H[0, 0] = H[1, 1] = 1.0
        if c.biased:
            H[0, 3] = H[1, 4] = 1.0  # a fix sees position + drift
        y = z - H @ self.s
        S = H @ self.P @ H.T + np.eye(2) * white
        nis = float(y @ np.linalg.solve(S, y))
        if nis > c.gate:
            self.outliers += 1
            if self.rejections < c.max_rejections:
                self.rejections += 1
                return
            # the jump persists: the robot really is elsewhere (e.g. odometry slipped) — re-anchor at the fix
            self.rejections = 0
            self.s[:2] = z - (self.s[3:] if c.biased else 0.0)
            self.P[:2, :] = 0.0
            self.P[:, :2] = 0.0
            self.P[0, 0] = self.P[1, 1] = white
            return
        self.rejections = 0
        self._correct(H, y, S)

    def _correct(self, H: np.ndarray, y: np.ndarray, S: np.ndarray) -> None:
        """The Kalman update for a linear measurement: H (m, n), innovation y (m,), its covariance S (m, m)."""
        K = self.P @ H.T @ np.linalg.inv(S)
        self.s = self.s + K @ y
        self.s[2] = wrap_angle(self.s[2])
        self.P = (np.eye(self.n) - K @ H) @ self.P

    def _compass(self, compass: float, odo_heading: float) -> None:
        y = wrap_angle(compass - odo_heading - self.s[2])
        S = self.P[2, 2] + self.config.compass_sigma**2
        K = self.P[:, 2] / S
        self.s = self.s + K * y
        self.s[2] = wrap_angle(self.s[2])
        self.P = self.P - np.outer(K, self.P[2, :])


class MapMatchedEstimator(FusedEstimator):
    """`FusedEstimator` (by default with the drifting GPS error in its state, τ 60 s) held to `route` (N, 2)
    metres east, north: after each fix its offset across the route is corrected towards 0 with σ
    `corridor_sigma` (see the module docstring)."""

    def __init__(
        self,
        geo: GeoReference,
        route: np.ndarray,
        config: FusionConfig | None = None,
        start: tuple[float, float] | None = None,
        start_sigma: float = 0.5,
        corridor_sigma: float = 1.0,
        window_m: float = 10.0,
    ):
        super().__init__(geo, config or FusionConfig(gps_bias_tau_s=60.0), start, start_sigma)
        self.route = np.asarray(route, dtype=np.float64).reshape(-1, 2)
        if len(self.route) < 2 or not corridor_sigma > 0:
            raise ValueError("MapMatchedEstimator: the route needs ≥ 2 points and corridor_sigma must be > 0")
        self.corridor_sigma, self.window_m = float(corridor_sigma), float(window_m)
        self.along: float | None = None

    def update(self, sensors: Sensors) -> Pose | None:
        before = self.fixes.last_t
        pose = super().update(sensors)
        if pose is None or (self.fixes.last_t == before and self.along is not None):
            return pose
        foot, _, self.along, tangent = polyline_nearest(self.route, self.s[:2], self.along, self.window_m)
        normal = np.array([-tangent[1], tangent[0]])
        H = np.zeros((1, self.n))
        H[0, :2] = normal
        y = np.array([-float(normal @ (self.s[:2] - foot))])
        S = H @ self.P @ H.T + self.corridor_sigma**2
        self._correct(H, y, S)
        return self.pose(sensors.t, float(sensors.odometry[2]))


ESTIMATORS = {
    "gps": GpsEstimator,
    "odometry": OdometryEstimator,
    "fused": FusedEstimator,
    "matched": MapMatchedEstimator,
}
POSITION_SOURCES = tuple(ESTIMATORS)


def build_estimator(name: str, geo: GeoReference, **kwargs) -> Estimator:
    """`gps` | `odometry` | `fused` | `matched` → an estimator around `geo` (kwargs: see each class; `start` for
    the last three, `route` (N, 2) metres for `matched`)."""
    if name not in ESTIMATORS:
        raise KeyError(f"unknown position source {name!r}; known: {sorted(ESTIMATORS)}")
    return ESTIMATORS[name](geo, **kwargs)


def route_estimator(
    name: str, geo: GeoReference, route: np.ndarray, start: tuple[float, float] | None = None
) -> Estimator:
    """`build_estimator` for a robot that follows `route` (N, 2) metres east, north around `geo`: `matched` is held
    to it; `start` (where the robot is placed, if known) for every source but `gps`."""
    kwargs: dict = {} if start is None or name == "gps" else {"start": start}
    if name == "matched":
        kwargs["route"] = route
    return build_estimator(name, geo, **kwargs)
