"""Traffic-light timing: one fixed cycle per intersection, shifted by a per-intersection offset.

Axes: "ew" traffic drives east–west, "ns" north–south. A pedestrian walking east–west crosses a north–south road,
so it may walk while east–west traffic has green (and north–south traffic is stopped). Cycle for "ew" vehicles:
green, yellow, all-red, then the same for "ns". Times in seconds of simulated time.
"""

from __future__ import annotations

import numpy as np

YELLOW_S = 3.0
ALL_RED_S = 2.0


class LightSchedule:
    """States of every signal in the city as a function of time.

    `offsets` (K, L) seconds per intersection (k = north–south road index, m = east–west road index).
    """

    def __init__(self, cycle_s: float, offsets: np.ndarray):
        self.cycle_s = float(cycle_s)
        self.offsets = np.asarray(offsets, dtype=np.float64)
        self.green_s = self.cycle_s / 2 - YELLOW_S - ALL_RED_S

    def _phase(self, k: int, m: int, axis: str, t: float) -> float:
        """Seconds since this axis's green began, in [0, cycle)."""
        shift = 0.0 if axis == "ew" else self.cycle_s / 2
        return (t + self.offsets[k, m] - shift) % self.cycle_s

    def vehicle_state(self, k: int, m: int, axis: str, t: float) -> str:
        """'green' | 'yellow' | 'red' for vehicles driving along `axis` through intersection (k, m)."""
        p = self._phase(k, m, axis, t)
        if p < self.green_s:
            return "green"
        if p < self.green_s + YELLOW_S:
            return "yellow"
        return "red"

    def pedestrian_state(self, k: int, m: int, walk_axis: str, t: float) -> str:
        """'green' | 'red' for pedestrians walking along `walk_axis` over a crossing of intersection (k, m)."""
        return "green" if self._phase(k, m, walk_axis, t) < self.green_s else "red"

    def green_left(self, k: int, m: int, walk_axis: str, t: float) -> float:
        """Seconds of pedestrian green remaining (0 when red): walkers do not start a crossing they cannot finish."""
        p = self._phase(k, m, walk_axis, t)
        return max(0.0, self.green_s - p)

    @property
    def red_s(self) -> float:
        """Seconds a pedestrian red lasts (the rest of the cycle after its green)."""
        return self.cycle_s - self.green_s

    def red_start(self, k: int, m: int, walk_axis: str) -> float:
        """The first time t in [0, cycle) at which the pedestrian red along `walk_axis` begins; it begins again
        every `cycle_s` seconds and lasts `red_s`."""
        shift = 0.0 if walk_axis == "ew" else self.cycle_s / 2
        return (self.green_s - self.offsets[k, m] + shift) % self.cycle_s
