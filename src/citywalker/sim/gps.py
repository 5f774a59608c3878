"""A phone-like GPS receiver: fixes at a fixed rate with white noise, a drifting bias and dropouts.

Error model per axis (east, north), at update k every Δ = 1/rate seconds:
    b_k = a·b_{k−1} + sqrt(1 − a²)·σ_b·w_k,   a = exp(−Δ/τ)       (first-order Gauss–Markov bias, stationary σ_b)
    fix_k = true_k + b_k + σ·v_k                                  (w, v standard normal)
and each update is lost with probability p_drop. The reported accuracy is the radius that holds the true position
with ~68 % probability for a 2-D Gaussian of per-axis σ_tot = sqrt(σ² + σ_b²): 1.515·σ_tot (as phones report).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citywalker.geometry import GeoReference
from citywalker.sim.config import GpsConfig

R68_2D = 1.515  # radius of 68 % probability of a 2-D standard normal


@dataclass(frozen=True)
class GpsFix:
    """One GPS fix: time (s), WGS-84 degrees, accuracy (metres, 68 % radius)."""

    t: float
    lat: float
    lon: float
    accuracy: float


class GpsModel:
    """Stateful receiver. `update(t, east_north)` returns a fix when one is due at time t, else None."""

    def __init__(self, cfg: GpsConfig, geo: GeoReference, rng: np.random.Generator, t0: float = 0.0):
        self.cfg = cfg
        self.geo = geo
        self.rng = rng
        self.period = 1.0 / cfg.rate_hz
        self.next_t = t0
        self.bias = rng.standard_normal(2) * cfg.bias_sigma_m
        self.a = math.exp(-self.period / cfg.bias_tau_s)
        self.accuracy = R68_2D * math.hypot(cfg.sigma_m, cfg.bias_sigma_m)
        self.last_error = np.zeros(2)

    def update(self, t: float, east_north: np.ndarray) -> GpsFix | None:
        """The fix due at time t (the true position is sampled at the call), or None between updates/on dropout.

        Call at least once per update period; updates missed between calls are skipped, not queued.
        """
        if t + 1e-9 < self.next_t:
            return None
        while self.next_t <= t + 1e-9:
            self.next_t += self.period
            self.bias = self.a * self.bias + math.sqrt(
                1 - self.a**2
            ) * self.cfg.bias_sigma_m * self.rng.standard_normal(2)
            noise = self.cfg.sigma_m * self.rng.standard_normal(2)
            dropped = self.rng.random() < self.cfg.dropout_prob
        if dropped:
            return None
        err = self.bias + noise
        self.last_error = err
        lat, lon = self.geo.to_latlon(np.asarray(east_north, dtype=np.float64) + err)
        return GpsFix(float(t), float(lat), float(lon), self.accuracy)


def gps_csv(fixes: list[GpsFix]) -> str:
    """The dataset's gps/<clip>.csv text: header `t,lat,lon,accuracy`, one fix a line."""
    lines = ["t,lat,lon,accuracy"] + [f"{f.t:.3f},{f.lat:.8f},{f.lon:.8f},{f.accuracy:.2f}" for f in fixes]
    return "\n".join(lines) + "\n"
