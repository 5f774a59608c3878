"""GPS fixes of a clip (`gps/<clip>.csv`: header `t,lat,lon,accuracy`, t in source seconds, accuracy in metres)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from citywalker.dataset.format import DatasetError

GPS_HEADER = "t,lat,lon,accuracy"


def read_gps(path: str | Path) -> np.ndarray:
    """Read a clip's GPS file → (N, 4) float64 rows (t, lat, lon, accuracy), sorted by strictly increasing t."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise DatasetError(f"{path}: cannot read GPS fixes: {e.strerror or e}") from e
    if not lines or lines[0].replace(" ", "") != GPS_HEADER:
        raise DatasetError(f"{path}: first line must be the header `{GPS_HEADER}`")
    rows = []
    for lineno, line in enumerate(lines[1:], 2):
        if not line.strip():
            continue
        parts = line.split(",")
        if len(parts) != 4:
            raise DatasetError(f"{path}:{lineno}: expected 4 comma-separated values, found {len(parts)}")
        try:
            vals = [float(p) for p in parts]
        except ValueError as e:
            raise DatasetError(f"{path}:{lineno}: not a number ({e})") from e
        if not np.isfinite(vals).all():
            raise DatasetError(f"{path}:{lineno}: NaN or infinite value")
        rows.append(vals)
    out = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
    if len(out) > 1 and not (np.diff(out[:, 0]) > 0).all():
        raise DatasetError(f"{path}: times must increase strictly")
    return out


def format_gps(rows: np.ndarray) -> str:
    """(N, 4) rows (t, lat, lon, accuracy) → the text of a GPS file."""
    body = "".join(f"{t:.6f},{lat:.9f},{lon:.9f},{acc:.3f}\n" for t, lat, lon, acc in np.asarray(rows))
    return GPS_HEADER + "\n" + body


def interpolate_fixes(fix_t: np.ndarray, fix_en: np.ndarray, times: np.ndarray, max_gap: float) -> np.ndarray:
    """Positions (len(times), 2) at `times`, linear between the two fixes around each time; NaN where no pair
    of fixes brackets the time within `max_gap` seconds (no extrapolation, no bridging of GPS outages)."""
    times = np.asarray(times, dtype=np.float64)
    out = np.full((len(times), 2), np.nan)
    if len(fix_t) == 0:
        return out
    hi = np.searchsorted(fix_t, times, side="left")
    for i, (t, h) in enumerate(zip(times, hi, strict=True)):
        if h < len(fix_t) and abs(fix_t[h] - t) < 1e-6:
            out[i] = fix_en[h]
        elif 0 < h < len(fix_t) and fix_t[h] - fix_t[h - 1] <= max_gap:
            w = (t - fix_t[h - 1]) / (fix_t[h] - fix_t[h - 1])
            out[i] = (1 - w) * fix_en[h - 1] + w * fix_en[h]
    return out
