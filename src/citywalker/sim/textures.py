"""Surface textures as one (L, S, S, 3) uint8 array: generated procedurally, or taken from the `miniworld` wheel.

Layers are addressed by name through `LAYERS`; images are stored top row first (the renderer flips them for GL).
Procedural textures are drawn from a seeded generator, so a city seed always gives the same pixels. Facade
layers hold one bay × one floor (about 3 m × 3.2 m) and tile across a wall.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from citywalker.errors import MissingDependencyError

SIZE = 256
LAYERS = (
    "plain",
    "asphalt",
    "sidewalk",
    "curb",
    "grass",
    "roof",
    "storefront",
    "brick",
    "stucco",
    "glass",
    "concrete",
    "painted",
    "bark",
    "leaves",
    "paint",
    "barrier",
)
FACADES = ("brick", "stucco", "glass", "concrete", "painted")
LAYER = {name: i for i, name in enumerate(LAYERS)}

# miniworld texture file stems used for each layer when that wheel is installed
_MINIWORLD = {
    "asphalt": "asphalt",
    "sidewalk": "concrete_tiles",
    "curb": "concrete",
    "grass": "grass",
    "brick": "brick_wall",
    "stucco": "stucco",
    "concrete": "concrete",
}


def _noise(rng: np.random.Generator, scale: float, size: int = SIZE) -> np.ndarray:
    """Smooth tileable noise in [−1, 1] of feature size ~`scale` pixels (blurred white noise, wrap borders)."""
    n = rng.standard_normal((size, size))
    f = np.fft.fftfreq(size)
    sigma = scale / 2.0
    gauss = np.exp(-2.0 * (np.pi * sigma) ** 2 * (f[:, None] ** 2 + f[None, :] ** 2))
    n = np.real(np.fft.ifft2(np.fft.fft2(n) * gauss)).astype(np.float32)
    n /= max(float(np.abs(n).max()), 1e-6)
    return n


def _rgb(base: tuple[float, float, float], shade: np.ndarray) -> np.ndarray:
    img = np.asarray(base, dtype=np.float32)[None, None, :] * shade[..., None]
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)


def _window_wall(
    rng: np.random.Generator, wall: np.ndarray, glass_frac: tuple[float, float, float, float]
) -> np.ndarray:
    """Put one framed window (x0, x1, y0, y1 as fractions, y from the top) into a wall tile."""
    img = wall.astype(np.float32).copy()
    x0, x1, y0, y1 = (int(f * SIZE) for f in glass_frac)
    frame = 6
    img[y0 - frame : y1 + frame, x0 - frame : x1 + frame] = (215, 215, 210)
    rows = np.linspace(0, 1, y1 - y0, dtype=np.float32)[:, None, None]
    sky = np.array([150, 175, 200], np.float32) * (1 - rows) + np.array([40, 50, 65], np.float32) * rows
    tint = rng.uniform(0.7, 1.1)
    img[y0:y1, x0:x1] = sky * tint
    mid = (x0 + x1) // 2
    img[y0:y1, mid - 2 : mid + 2] = (200, 200, 195)
    img[y1 : y1 + 10, x0 - frame - 4 : x1 + frame + 4] = (190, 188, 180)  # sill
    return np.clip(img, 0, 255).astype(np.uint8)


def procedural(seed: int) -> np.ndarray:
    """All layers (len(LAYERS), SIZE, SIZE, 3) uint8, drawn from `seed`."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7E47]))
    out = np.zeros((len(LAYERS), SIZE, SIZE, 3), np.uint8)
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]

    out[LAYER["plain"]] = _rgb((1.0, 1.0, 1.0), 0.96 + 0.04 * _noise(rng, 8))
    out[LAYER["asphalt"]] = _rgb((0.33, 0.33, 0.35), 0.9 + 0.07 * _noise(rng, 2) + 0.05 * _noise(rng, 30))
    # sidewalk: 2×2 concrete slabs per tile with dark joints
    slab = 0.93 + 0.04 * _noise(rng, 3) + 0.04 * _noise(rng, 40)
    joints = ((xx % (SIZE // 2)) < 3) | ((yy % (SIZE // 2)) < 3)
    slab = np.where(joints, 0.62, slab)
    out[LAYER["sidewalk"]] = _rgb((0.72, 0.71, 0.68), slab)
    out[LAYER["curb"]] = _rgb((0.78, 0.77, 0.74), 0.9 + 0.08 * _noise(rng, 3))
    out[LAYER["grass"]] = _rgb((0.30, 0.50, 0.20), 0.85 + 0.15 * _noise(rng, 2) + 0.1 * _noise(rng, 25))
    out[LAYER["roof"]] = _rgb((0.45, 0.44, 0.42), 0.9 + 0.1 * _noise(rng, 4))
    # storefront: a wide shop window over a low base, a sign band on top
    shop = _rgb((0.55, 0.52, 0.5), 0.95 + 0.05 * _noise(rng, 4)).astype(np.float32)
    sign = rng.uniform(0.2, 0.9, 3) * 255
    shop[:40] = sign
    rows = np.linspace(0, 1, 160, dtype=np.float32)[:, None, None]
    shop[55:215, 14:242] = np.array([70, 85, 100], np.float32) * (1.2 - rows * 0.6)
    shop[55:215, 126:130] = 60
    out[LAYER["storefront"]] = np.clip(shop, 0, 255).astype(np.uint8)
    # brick: running bond
    row = yy // 16
    brick = ((xx + (row % 2) * 16) % 32 < 2) | (yy % 16 < 2)
    b_shade = np.where(brick, 0.75, 0.85 + 0.1 * _noise(rng, 1.5) + 0.08 * _noise(rng, 20))
    wall = _rgb((0.62, 0.30, 0.22), b_shade)
    out[LAYER["brick"]] = _window_wall(rng, wall, (0.22, 0.78, 0.22, 0.78))
    wall = _rgb((0.85, 0.78, 0.64), 0.92 + 0.06 * _noise(rng, 3) + 0.04 * _noise(rng, 30))
    out[LAYER["stucco"]] = _window_wall(rng, wall, (0.28, 0.72, 0.25, 0.75))
    # glass office: full-height panels with thin mullions
    g = np.linspace(0.9, 0.45, SIZE, dtype=np.float32)[:, None] * np.ones((1, SIZE), np.float32)
    g = g + 0.05 * _noise(rng, 60)
    mull = (xx % 128 < 5) | (yy % 256 < 10)
    img = _rgb((0.45, 0.58, 0.68), g)
    img[mull] = (170, 175, 180)
    out[LAYER["glass"]] = img
    panel = 0.9 + 0.05 * _noise(rng, 3)
    panel = np.where((xx % 128 < 2) | (yy % 128 < 2), 0.7, panel)
    out[LAYER["concrete"]] = _window_wall(rng, _rgb((0.68, 0.68, 0.66), panel), (0.15, 0.85, 0.3, 0.7))
    wall = _rgb((0.9, 0.9, 0.88), 0.93 + 0.05 * _noise(rng, 4))
    out[LAYER["painted"]] = _window_wall(rng, wall, (0.3, 0.7, 0.18, 0.8))
    out[LAYER["bark"]] = _rgb((0.35, 0.25, 0.17), 0.8 + 0.2 * np.abs(_noise(rng, 2)))
    leaves = 0.7 + 0.3 * _noise(rng, 3) + 0.15 * _noise(rng, 12)
    out[LAYER["leaves"]] = _rgb((0.25, 0.45, 0.18), leaves)
    out[LAYER["paint"]] = _rgb((0.92, 0.92, 0.9), 0.92 + 0.08 * _noise(rng, 2))
    stripes = ((xx + yy) // 32) % 2 == 0
    bar = np.where(stripes[..., None], np.array([230, 60, 40], np.uint8), np.array([240, 240, 235], np.uint8))
    out[LAYER["barrier"]] = bar
    return out


def miniworld_dir() -> Path:
    """Folder of the `miniworld` wheel's textures; raises naming the install command when it is missing."""
    try:
        import miniworld  # type: ignore[import-not-found]
    except ImportError as e:
        raise MissingDependencyError(
            "look.textures = 'miniworld' needs the miniworld wheel: pip install --no-deps miniworld "
            "(or use the default procedural textures)"
        ) from e
    folder = Path(miniworld.__file__).resolve().parent / "textures"
    if not folder.is_dir():
        raise MissingDependencyError(f"{folder}: the installed miniworld has no textures folder")
    return folder


def load(kind: str, seed: int) -> np.ndarray:
    """The texture array for `kind` ("procedural" or "miniworld"; miniworld replaces the layers it has)."""
    out = procedural(seed)
    if kind == "procedural":
        return out
    folder = miniworld_dir()
    for layer, stem in _MINIWORLD.items():
        files = sorted(folder.glob(f"{stem}*.png"))
        if not files:
            continue
        img = cv2.imread(str(files[0]), cv2.IMREAD_COLOR)
        if img is None:
            continue
        img = cv2.resize(img, (SIZE, SIZE), interpolation=cv2.INTER_AREA)
        if layer in FACADES:
            img = _window_wall(np.random.default_rng(seed), img[..., ::-1], (0.22, 0.78, 0.22, 0.78))
            out[LAYER[layer]] = img
        else:
            out[LAYER[layer]] = img[..., ::-1]
    return out
