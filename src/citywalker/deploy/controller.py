"""Waypoints → velocity command (v, ω): look-ahead pure pursuit with limits, a watchdog and a stop on arrival.

Input waypoints are metres in the agent frame (x = right, y = forward), spaced `dt` seconds apart — one label
step of the policy that made them (`Plan.dt`, from its checkpoint's label rate). The heading error to the
look-ahead waypoint is `atan2(x, y)` — measured from forward, positive to the right — so a waypoint behind the
robot gives an error near ±180° and the robot turns towards the correct side (the ViNT controller's
`arctan(dy / dx)` folds "behind" onto "ahead" and turns the wrong way).

Output ω follows the robot convention: positive = turn left (counter-clockwise seen from above), i.e. the
*opposite* sign of the agent-frame angle. v is never negative (no reversing on a sidewalk).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ControllerConfig:
    """Attributes:
    max_v: m/s, forward speed limit.
    max_omega: rad/s, turn-rate limit (both directions).
    lookahead: metres; the controller steers at the first waypoint at least this far away (else the last).
    turn_in_place: radians; above this heading error the robot stops and turns on the spot.
    turn_gain: rad/s of ω per radian of heading error when turning on the spot.
    face_tolerance: radians; a robot standing (`face`) turns towards its target until within this of it.
    frame_timeout: seconds; a plan made from a frame older than this commands zero velocity.
    position_timeout: seconds; a position older than this commands zero velocity (phone GPS gives 1 fix/s and
        drops some, so this is longer than `frame_timeout`).
    """

    max_v: float = 1.0
    max_omega: float = 1.0
    lookahead: float = 1.0
    turn_in_place: float = math.radians(60.0)
    turn_gain: float = 1.5
    face_tolerance: float = math.radians(10.0)
    frame_timeout: float = 1.0
    position_timeout: float = 3.0

    def __post_init__(self) -> None:
        for name in ("max_v", "max_omega", "turn_gain", "frame_timeout", "position_timeout"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ControllerConfig.{name} must be positive, got {getattr(self, name)}")
        if self.lookahead < 0 or not (0 < self.turn_in_place <= math.pi) or not (0 <= self.face_tolerance <= math.pi):
            raise ValueError(
                "ControllerConfig: lookahead must be ≥ 0, turn_in_place in (0, π], face_tolerance in [0, π]"
            )


@dataclass(frozen=True)
class Command:
    """A velocity command: v m/s forward, omega rad/s (positive = left); `status` says why (ok, arrived,
    stale_frame, stale_position, no_plan), `target` the look-ahead waypoint used (agent frame, metres)."""

    v: float
    omega: float
    status: str = "ok"
    target: tuple[float, float] | None = None

    @property
    def is_stop(self) -> bool:
        return self.v == 0.0 and self.omega == 0.0


class Controller:
    """Turns the latest plan into (v, ω). Stateless apart from its config, so it can run at any rate."""

    def __init__(self, config: ControllerConfig | None = None):
        self.config = config or ControllerConfig()

    def pick_target(self, waypoints: np.ndarray) -> tuple[int, np.ndarray]:
        """Index and (2,) position of the look-ahead waypoint in (K, 2) agent-frame metres."""
        dist = np.linalg.norm(waypoints, axis=1)
        far = np.flatnonzero(dist >= self.config.lookahead)
        k = int(far[0]) if len(far) else len(waypoints) - 1
        return k, waypoints[k]

    def track(self, waypoints: np.ndarray, dt: float) -> Command:
        """(K, 2) agent-frame metres (x right, y forward), waypoint k reached after (k + 1) · dt seconds."""
        if not dt > 0:
            raise ValueError(f"Controller: waypoint spacing dt must be positive seconds, got {dt}")
        wp = np.asarray(waypoints, dtype=np.float64)
        if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) == 0:
            raise ValueError(f"Controller: waypoints must be (K, 2) metres, got shape {wp.shape}")
        if not np.all(np.isfinite(wp)):
            raise ValueError("Controller: waypoints contain NaN or infinite values")
        c = self.config
        k, (x, y) = self.pick_target(wp)
        d = math.hypot(x, y)
        target = (float(x), float(y))
        if d < 1e-6:
            return Command(0.0, 0.0, "ok", target)
        alpha = math.atan2(x, y)  # from forward, positive to the right
        if abs(alpha) > c.turn_in_place:
            return Command(0.0, self._spot_turn(alpha), "ok", target)
        v = min(c.max_v, d / ((k + 1) * dt)) * math.cos(alpha)
        omega = -2.0 * v * math.sin(alpha) / d  # pure pursuit: curvature 2 sin(α) / d, left positive
        if abs(omega) > c.max_omega:  # keep the curvature, slow down
            scale = c.max_omega / abs(omega)
            v, omega = v * scale, omega * scale
        return Command(float(v), float(omega), "ok", target)

    def face(self, target: np.ndarray, now: float, frame_time: float, position_time: float, status: str) -> Command:
        """Stand, turning on the spot towards `target` (agent-frame metres) until it lies within `face_tolerance`
        ahead: a robot waiting at a curb faces the crossing, where its signal is, as the walkers it learnt from
        do. Zero on stale inputs, as `command`."""
        stale = self._stale(now, frame_time, position_time)
        if stale is not None:
            return stale
        x, y = (float(v) for v in target)
        alpha = math.atan2(x, y)  # from forward, positive to the right
        if math.hypot(x, y) < 1e-6 or abs(alpha) <= self.config.face_tolerance:
            return Command(0.0, 0.0, status)
        return Command(0.0, self._spot_turn(alpha), status, (x, y))

    def _spot_turn(self, alpha: float) -> float:
        """ω (left positive) that turns on the spot towards a heading error `alpha` (positive to the right)."""
        return -math.copysign(min(self.config.max_omega, self.config.turn_gain * abs(alpha)), alpha)

    def _stale(self, now: float, frame_time: float | None, position_time: float | None) -> Command | None:
        """The watchdog: a stop when the frame or the position is older than its timeout (or missing), else None."""
        if frame_time is None or now - frame_time > self.config.frame_timeout:
            return Command(0.0, 0.0, "stale_frame")
        if position_time is None or now - position_time > self.config.position_timeout:
            return Command(0.0, 0.0, "stale_position")
        return None

    def command(
        self,
        waypoints: np.ndarray | None,
        now: float,
        frame_time: float | None,
        position_time: float | None,
        arrived: bool = False,
        dt: float | None = None,
    ) -> Command:
        """The full decision: stop on arrival, watchdog on stale inputs (seconds on one clock), else track.

        `frame_time` is the time of the frame the waypoints were predicted from; `position_time` that of the
        newest position measurement; `dt` the waypoints' spacing in seconds (`Plan.dt`)."""
        if arrived:
            return Command(0.0, 0.0, "arrived")
        stale = self._stale(now, frame_time, position_time)
        if stale is not None:
            return stale
        if waypoints is None:
            return Command(0.0, 0.0, "no_plan")
        if dt is None:
            raise ValueError("Controller.command: waypoints need their spacing dt (seconds; Plan.dt)")
        return self.track(waypoints, dt)
