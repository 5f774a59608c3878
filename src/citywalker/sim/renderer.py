"""Offscreen OpenGL rendering of a `World` with moderngl: EGL (Mesa llvmpipe on a CPU, or a GPU driver).

The static city is one indexed mesh (a texture array, per-vertex tint, signal lamps lit from a per-frame state
array) drawn chunk by chunk inside the view: closed solids with their back faces culled, then the two-sided
surfaces (`meshes.MeshBuilder`). One instanced call draws the pedestrians (animated in the vertex shader); the
sky comes last, on the far plane, so its shader runs only where nothing else was drawn. Sun and ambient light
come from the time of day; exponential fog blends into the horizon colour. No anisotropic filtering (ten times
slower on llvmpipe for little gain at these sizes).

`render` returns RGB uint8 (H, W, 3), top row first, drawn with exactly the projection of
`citywalker.sim.camera.project`; `depth` returns the metric depth of the last frame, for visibility tests.
`render` = `submit` (queue the draws and hand them to the rasteriser threads) + `read` (wait for the pixels), so
a caller can overlap its own work with the rasterisation of a frame.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.errors import MissingDependencyError
from citywalker.sim.camera import FAR_M, NEAR_M, Lens, depth_from_buffer, gl_projection, world_to_camera
from citywalker.sim.config import LookConfig
from citywalker.sim.meshes import PED_FLOATS, STATIC_FLOATS, city_geometry, pedestrian_mesh
from citywalker.sim.world import World

MAX_SIGNALS = 1024
CHUNK_M = 40.0
PED_INSTANCE_FLOATS = 16

_LIGHTING = """
uniform vec3 u_sun_dir;
uniform vec3 u_sun_col;
uniform vec3 u_amb;
uniform vec3 u_fog_col;
uniform float u_fog;
vec3 shade(vec3 albedo, vec3 n, float dist) {
    n = normalize(n);
    float ndl = max(dot(n, u_sun_dir), 0.0);
    vec3 col = albedo * (u_amb * (0.8 + 0.2 * n.z) + u_sun_col * ndl);
    return mix(u_fog_col, col, exp(-u_fog * dist));
}
"""

_STATIC_VS = """
#version 330
uniform mat4 u_view;
uniform mat4 u_proj;
uniform float u_states[MAX_SIGNALS];
in vec3 in_pos; in vec3 in_nrm; in vec2 in_uv; in float in_layer; in vec3 in_tint; in float in_sig; in float in_lamp;
out vec3 v_nrm; out vec2 v_uv; flat out float v_layer; out vec3 v_tint; out vec3 v_pc; flat out vec4 v_emis;
void main() {
    vec4 pc = u_view * vec4(in_pos, 1.0);
    gl_Position = u_proj * pc;
    v_pc = pc.xyz;
    v_nrm = in_nrm; v_uv = in_uv; v_layer = in_layer; v_tint = in_tint;
    v_emis = vec4(0.0);
    if (in_sig >= 0.0) {
        float state = u_states[int(in_sig)];
        vec3 c = in_lamp < 0.5 ? vec3(1.0, 0.12, 0.05) : (in_lamp < 1.5 ? vec3(1.0, 0.7, 0.0) : vec3(0.2, 1.0, 0.45));
        v_emis = vec4(abs(state - in_lamp) < 0.5 ? c : c * 0.12, 1.0);
    }
}
""".replace("MAX_SIGNALS", str(MAX_SIGNALS))

_STATIC_FS = (
    """
#version 330
uniform sampler2DArray u_tex;
in vec3 v_nrm; in vec2 v_uv; flat in float v_layer; in vec3 v_tint; in vec3 v_pc; flat in vec4 v_emis;
out vec4 f_color;
"""
    + _LIGHTING
    + """
void main() {
    vec3 albedo = texture(u_tex, vec3(v_uv, v_layer)).rgb * v_tint;
    float v_dist = length(v_pc);  // per pixel: large triangles would get wrong fog from interpolated distances
    vec3 col = v_emis.a > 0.5 ? mix(u_fog_col, v_emis.rgb, exp(-u_fog * v_dist)) : shade(albedo, v_nrm, v_dist);
    f_color = vec4(col, 1.0);
}
"""
)

_PED_VS = """
#version 330
uniform mat4 u_view;
uniform mat4 u_proj;
in vec3 in_pos; in vec3 in_nrm; in float in_pivot; in float in_swing; in float in_slot;
in vec4 i_pose;    // x, y, z, heading (radians from north, clockwise)
in vec3 i_gait;    // phase (radians), swing amplitude (radians), height scale
in vec3 i_shirt; in vec3 i_pants; in vec3 i_skin;
out vec3 v_nrm; out vec3 v_col; out float v_dist;
void main() {
    vec3 p = in_pos;
    if (in_pivot > 0.0) {
        float a = i_gait.y * in_swing * sin(i_gait.x);
        float dz = p.z - in_pivot;
        p = vec3(p.x, p.y * cos(a) - dz * sin(a), in_pivot + p.y * sin(a) + dz * cos(a));
    }
    p *= i_gait.z;
    float c = cos(i_pose.w), s = sin(i_pose.w);
    vec3 w = vec3(p.x * c + p.y * s, -p.x * s + p.y * c, p.z) + i_pose.xyz;
    v_nrm = vec3(in_nrm.x * c + in_nrm.y * s, -in_nrm.x * s + in_nrm.y * c, in_nrm.z);
    v_col = in_slot < 0.5 ? i_shirt : (in_slot < 1.5 ? i_pants : (in_slot < 2.5 ? i_skin : vec3(0.08)));
    vec4 pc = u_view * vec4(w, 1.0);
    v_dist = length(pc.xyz);
    gl_Position = u_proj * pc;
}
"""

_PED_FS = (
    """
#version 330
in vec3 v_nrm; in vec3 v_col; in float v_dist;
out vec4 f_color;
"""
    + _LIGHTING
    + """
void main() { f_color = vec4(shade(v_col, v_nrm, v_dist), 1.0); }
"""
)

_SKY_VS = """
#version 330
in vec2 in_xy;
void main() { gl_Position = vec4(in_xy, 1.0, 1.0); }  // on the far plane: drawn last, only where nothing else is
"""

_SKY_FS = """
#version 330
uniform mat3 u_c2w;
uniform vec4 u_k;      // fx, fy, cx, cy
uniform vec2 u_size;   // width, height
uniform vec3 u_zenith;
uniform vec3 u_fog_col;
uniform vec3 u_sun_dir;
uniform vec3 u_sun_col;
out vec4 f_color;
void main() {
    vec2 px = vec2(gl_FragCoord.x, u_size.y - gl_FragCoord.y);
    vec3 d = normalize(u_c2w * vec3((px.x - u_k.z) / u_k.x, (px.y - u_k.w) / u_k.y, 1.0));
    float el = max(d.z, 0.0);
    vec3 col = mix(u_fog_col, u_zenith, pow(el, 0.6));
    col += u_sun_col * 0.6 * pow(max(dot(d, u_sun_dir), 0.0), 300.0);
    f_color = vec4(col, 1.0);
}
"""


class RendererUnavailable(MissingDependencyError):
    """No OpenGL context could be created; the message says what is missing."""


def create_context():
    """A standalone OpenGL 3.3 context: EGL first (headless), then the platform default."""
    try:
        import moderngl
    except ImportError as e:
        raise RendererUnavailable("the simulator needs moderngl: pip install moderngl") from e
    errors = []
    for kwargs in ({"backend": "egl"}, {}):
        try:
            return moderngl.create_standalone_context(require=330, **kwargs)
        except Exception as e:  # noqa: BLE001 - moderngl raises plain Exceptions for every failure
            errors.append(f"{kwargs.get('backend', 'default')}: {e}")
    raise RendererUnavailable(
        "cannot create an OpenGL 3.3 context for the simulator (" + "; ".join(errors) + "). Headless machines need "
        "EGL and Mesa's software rasteriser: apt-get install libegl1 libgl1-mesa-dri (Debian/Ubuntu), or a GPU driver"
    )


def _gl_flush(ctx):
    """glFlush of `ctx` (hands the queued draws to the rasteriser threads without waiting), or None where the
    context's loader does not expose it (the frame is then rasterised when it is read)."""
    try:
        import ctypes

        address = ctx.mglo._context.load("glFlush")
        return ctypes.CFUNCTYPE(None)(address) if address else None
    except Exception:  # noqa: BLE001 - a private moderngl attribute: any failure means no early flush
        return None


PERSON_SPHERE = (0.9, 1.25)  # centre height and radius (metres, times the height scale) holding a walking person


def _spheres_in_view(feet: np.ndarray, scale: np.ndarray, pose: np.ndarray, k: Intrinsics, width: int, height: int):
    """(N,) bool: people (feet (N, 3) world metres, height scale (N,)) whose bounding sphere is not wholly outside
    one of the view frustum's side planes or behind the near plane."""
    centre = np.asarray(feet, dtype=np.float64).copy()
    centre[:, 2] += PERSON_SPHERE[0] * scale
    radius = PERSON_SPHERE[1] * np.asarray(scale, dtype=np.float64)
    w2c = world_to_camera(pose)
    pc = centre @ w2c[:3, :3].T + w2c[:3, 3]
    x, y, z = pc[:, 0], pc[:, 1], pc[:, 2]
    inside = z > NEAR_M - radius
    for u, lo, hi, f in ((x, -k.cx, width - k.cx, k.fx), (y, -k.cy, height - k.cy, k.fy)):
        for edge, sign in ((hi / f, 1.0), (-lo / f, -1.0)):  # sign * u <= edge * z inside the plane
            inside &= (sign * u - edge * z) / math.sqrt(1.0 + edge * edge) <= radius
    return inside


@dataclass
class Lighting:
    """Sun and sky for a time of day (hours of local solar time)."""

    sun_dir: np.ndarray
    sun_col: np.ndarray
    ambient: np.ndarray
    horizon: np.ndarray
    zenith: np.ndarray

    @classmethod
    def at(cls, hour: float) -> Lighting:
        day = float(np.clip((hour - 6.0) / 12.0, 0.0, 1.0))
        el = math.radians(max(62.0 * math.sin(math.pi * day), 3.0))
        az = math.radians(90.0 + 180.0 * day)  # east in the morning, south at noon, west in the evening
        sun = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])
        low = float(np.clip(1.0 - math.degrees(el) / 25.0, 0.0, 1.0))  # 1 near sunrise/sunset
        sun_col = np.array([1.0, 0.93 - 0.25 * low, 0.82 - 0.45 * low]) * (0.95 - 0.35 * low)
        ambient = np.array([0.47, 0.5, 0.56]) * (1.0 - 0.3 * low) + np.array([0.08, 0.03, 0.0]) * low
        horizon = np.array([0.78, 0.82, 0.86]) * (1 - low) + np.array([0.95, 0.7, 0.5]) * low
        zenith = np.array([0.35, 0.55, 0.85]) * (1 - 0.4 * low)
        return cls(sun, sun_col, ambient, horizon, zenith)


@dataclass
class PedestrianInstances:
    """Per-pedestrian render state, arrays of length N: positions (N, 3) world metres (feet), heading (N,)
    radians from north clockwise, gait phase (N,) radians, swing amplitude (N,), height scale (N,),
    colours (N, 3, 3) [shirt, trousers, skin] in [0, 1]."""

    pos: np.ndarray
    heading: np.ndarray
    phase: np.ndarray
    amplitude: np.ndarray
    scale: np.ndarray
    colours: np.ndarray

    def packed(self) -> np.ndarray:
        n = len(self.heading)
        out = np.empty((n, PED_INSTANCE_FLOATS), np.float32)
        out[:, 0:3] = self.pos
        out[:, 3] = self.heading
        out[:, 4] = self.phase
        out[:, 5] = self.amplitude
        out[:, 6] = self.scale
        out[:, 7:16] = self.colours.reshape(n, 9)
        return out


class Renderer:
    """Renders one world; create once (context, meshes and textures are built here) and call `render` per frame."""

    def __init__(self, world: World, look: LookConfig, textures: np.ndarray, max_pedestrians: int = 2048):
        os.environ.setdefault("MESA_GL_VERSION_OVERRIDE", "3.3")
        self.world = world
        self.ctx = create_context()
        ctx = self.ctx
        self.look = look
        self.light = Lighting.at(look.time_of_day_h)
        if len(world.signals) > MAX_SIGNALS:
            raise ValueError(f"{len(world.signals)} signals exceed the renderer's {MAX_SIGNALS}; use fewer blocks")
        self.static_prog = ctx.program(vertex_shader=_STATIC_VS, fragment_shader=_STATIC_FS)
        self.ped_prog = ctx.program(vertex_shader=_PED_VS, fragment_shader=_PED_FS)
        self.sky_prog = ctx.program(vertex_shader=_SKY_VS, fragment_shader=_SKY_FS)
        mesh = city_geometry(world)
        verts = mesh.array()
        assert verts.shape[1] == STATIC_FLOATS
        verts = self._chunk(verts, mesh.two_sided_mask())
        # shared vertices are shaded once (llvmpipe runs vertex shaders on one thread; this halves the work)
        uniq, index = np.unique(verts, axis=0, return_inverse=True)
        self.n_static = len(verts)
        self.static_vbo = ctx.buffer(np.ascontiguousarray(uniq, dtype=np.float32).tobytes())
        self.static_ibo = ctx.buffer(index.reshape(-1).astype(np.uint32).tobytes())
        self.static_vao = ctx.vertex_array(
            self.static_prog,
            [
                (
                    self.static_vbo,
                    "3f 3f 2f 1f 3f 1f 1f",
                    "in_pos",
                    "in_nrm",
                    "in_uv",
                    "in_layer",
                    "in_tint",
                    "in_sig",
                    "in_lamp",
                )
            ],
            index_buffer=self.static_ibo,
            index_element_size=4,
        )
        ped = pedestrian_mesh()
        assert ped.shape[1] == PED_FLOATS
        ped_uniq, ped_index = np.unique(ped, axis=0, return_inverse=True)  # a box corner is shaded once per face
        self.ped_vbo = ctx.buffer(np.ascontiguousarray(ped_uniq, dtype=np.float32).tobytes())
        self.ped_ibo = ctx.buffer(ped_index.reshape(-1).astype(np.uint32).tobytes())
        self.max_peds = max_pedestrians
        self.inst_vbo = ctx.buffer(reserve=max_pedestrians * PED_INSTANCE_FLOATS * 4, dynamic=True)
        self.ped_vao = ctx.vertex_array(
            self.ped_prog,
            [
                (self.ped_vbo, "3f 3f 4x 1f 1f 1f", "in_pos", "in_nrm", "in_pivot", "in_swing", "in_slot"),
                (self.inst_vbo, "4f 3f 3f 3f 3f/i", "i_pose", "i_gait", "i_shirt", "i_pants", "i_skin"),
            ],
            index_buffer=self.ped_ibo,
            index_element_size=4,
        )
        self.sky_vbo = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], np.float32).tobytes())
        self.sky_vao = ctx.vertex_array(self.sky_prog, [(self.sky_vbo, "2f", "in_xy")])
        tex = np.ascontiguousarray(textures[:, ::-1])  # GL wants the bottom row first
        layers, size = tex.shape[0], tex.shape[1]
        self.tex = ctx.texture_array((size, size, layers), 3, tex.tobytes())
        self.tex.build_mipmaps()
        import moderngl

        self.tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        self.tex.anisotropy = 1.0
        self._fbos: dict[tuple[int, int], object] = {}
        self._last_fbo = None
        self._lenses: dict[tuple, Lens] = {}  # distorted cameras seen, with their pinhole views and maps
        self._last_lens: Lens | None = None
        self._rgb_buf: bytearray | None = None
        self._gl_flush = _gl_flush(ctx)
        self._set_lighting()

    def _chunk(self, verts: np.ndarray, two_sided: np.ndarray) -> np.ndarray:
        """Sort triangles into CHUNK_M square tiles so `render` can skip tiles outside the view frustum, one-sided
        triangles (drawn with back faces culled) before two-sided ones, each in their original order.

        Triangles larger than a tile (the ground) go to always-drawn chunks. Sets self._runs: per chunk (first
        vertex, vertex count), self._run_two_sided and self._run_always (C,) bool, self._boxes (C, 2, 3) AABB
        min/max corners and self._corners (C, 8, 3) their eight corners.
        """
        tri = verts.reshape(-1, 3, STATIC_FLOATS)
        pts = tri[:, :, :3]
        lo, hi = pts.min(axis=1), pts.max(axis=1)
        big = ((hi - lo)[:, :2] > CHUNK_M).any(axis=1)
        cell = np.floor(pts.mean(axis=1)[:, :2] / CHUNK_M).astype(np.int64)
        cell -= cell.min(axis=0)
        key = np.where(big, -1, cell[:, 0] * 100000 + cell[:, 1]) + 1  # 0: always drawn
        key += np.asarray(two_sided, dtype=np.int64) * 10**12
        order = np.argsort(key, kind="stable")
        tri, key, lo, hi = tri[order], key[order], lo[order], hi[order]
        uniq, first, counts = np.unique(key, return_index=True, return_counts=True)
        self._runs = np.stack([first * 3, counts * 3], axis=1)
        self._run_two_sided = uniq >= 10**12
        self._run_always = uniq % 10**12 == 0
        self._boxes = b = np.stack([np.minimum.reduceat(lo, first), np.maximum.reduceat(hi, first)], axis=1)
        self._corners = np.stack(
            [np.stack([b[:, i >> 2 & 1, 0], b[:, i >> 1 & 1, 1], b[:, i & 1, 2]], axis=1) for i in range(8)], axis=1
        )  # (C, 8, 3) box corners
        return np.ascontiguousarray(tri.reshape(-1, STATIC_FLOATS))

    def _visible_runs(
        self, pose: np.ndarray, k: Intrinsics, width: int, height: int
    ) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
        """(first, count) vertex runs of the chunks that may be seen, one-sided and two-sided; adjacent chunks are
        merged."""
        b = self._boxes
        w2c = world_to_camera(pose)
        pc = self._corners @ w2c[:3, :3].T + w2c[:3, 3]
        x, y, z = pc[..., 0], pc[..., 1], pc[..., 2]
        out = (
            (z < NEAR_M).all(axis=1)
            | (x > (width - k.cx) / k.fx * z).all(axis=1)
            | (x < -k.cx / k.fx * z).all(axis=1)
            | (y > (height - k.cy) / k.fy * z).all(axis=1)
            | (y < -k.cy / k.fy * z).all(axis=1)
        )
        c = pose[:3, 3]
        dist = np.linalg.norm(np.maximum(np.maximum(b[:, 0] - c, c - b[:, 1]), 0.0), axis=1)
        out |= dist > self._draw_distance
        out &= ~self._run_always
        groups: tuple[list[tuple[int, int]], list[tuple[int, int]]] = ([], [])
        for j in np.nonzero(~out)[0]:
            runs = groups[int(self._run_two_sided[j])]
            first, count = int(self._runs[j, 0]), int(self._runs[j, 1])
            if runs and runs[-1][0] + runs[-1][1] == first:
                runs[-1] = (runs[-1][0], runs[-1][1] + count)
            else:
                runs.append((first, count))
        return groups

    def _set_lighting(self) -> None:
        L = self.light
        fog = self.look.fog_density
        for prog in (self.static_prog, self.ped_prog):
            prog["u_sun_dir"].value = tuple(L.sun_dir)
            prog["u_sun_col"].value = tuple(L.sun_col)
            prog["u_amb"].value = tuple(L.ambient)
            prog["u_fog_col"].value = tuple(L.horizon)
            prog["u_fog"].value = fog
        self.sky_prog["u_zenith"].value = tuple(L.zenith)
        self.sky_prog["u_fog_col"].value = tuple(L.horizon)
        self.sky_prog["u_sun_dir"].value = tuple(L.sun_dir)
        self.sky_prog["u_sun_col"].value = tuple(L.sun_col)
        # beyond this distance fog leaves less than 1 % of a surface's colour
        self._draw_distance = min(FAR_M, 4.6 / fog) if fog > 0 else FAR_M

    def set_look(self, look: LookConfig) -> None:
        """Change time of day and fog between frames (textures stay)."""
        self.look = look
        self.light = Lighting.at(look.time_of_day_h)
        self._set_lighting()

    def _fbo(self, width: int, height: int):
        key = (width, height)
        if key not in self._fbos:
            self._fbos[key] = self.ctx.framebuffer(
                color_attachments=[self.ctx.renderbuffer((width, height), 3)],
                depth_attachment=self.ctx.depth_renderbuffer((width, height)),
            )
        return self._fbos[key]

    def render(self, *frame: Any, **named: Any) -> np.ndarray:
        """RGB (height, width, 3) uint8 of the frame `submit(*frame, **named)` describes (camera-to-world pose,
        OpenCV axes, intrinsics, size, simulated time, pedestrians), waited for."""
        self.submit(*frame, **named)
        return self.read()

    def submit(
        self,
        pose: np.ndarray,
        k: Intrinsics,
        width: int,
        height: int,
        t: float = 0.0,
        pedestrians: PedestrianInstances | None = None,
    ) -> None:
        """Start drawing a frame (the arguments of `render`) and return without waiting for its pixels.

        This thread shades the vertices and bins the triangles; a glFlush then hands the frame to llvmpipe's
        rasteriser threads, which fill it while the caller does something else (the next simulation step, the
        annotations of the previous frame); `read` waits for the pixels.
        """
        self._last_lens = None
        if k.distorted:  # a real lens: a wider pinhole view, resampled into the frame when read
            key = (k.fx, k.fy, k.cx, k.cy, k.k1, k.k2, k.k3, width, height)
            if key not in self._lenses:
                self._lenses[key] = Lens(k, (width, height))
            self._last_lens = self._lenses[key]
            k, (width, height) = self._last_lens.render, self._last_lens.render_size
        with self.ctx:  # make this context current: another renderer in the process may have switched it
            self._draw(pose, k, width, height, t, pedestrians)
            if self._gl_flush is not None:
                self._gl_flush()

    def _draw(self, pose, k, width, height, t, pedestrians) -> None:
        import moderngl

        ctx = self.ctx
        fbo = self._fbo(width, height)
        fbo.use()
        ctx.viewport = (0, 0, width, height)
        ctx.clear(*self.light.horizon, 1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        view = world_to_camera(pose).astype(np.float32)
        proj = gl_projection(k, width, height, NEAR_M, FAR_M).astype(np.float32)
        states = np.zeros(MAX_SIGNALS, np.float32)
        code = {"red": 0.0, "yellow": 1.0, "green": 2.0}
        for i, s in enumerate(self.world.signals):
            states[i] = code[self.world.signal_state(s, t)]
        for prog in (self.static_prog, self.ped_prog):
            prog["u_view"].write(view.T.tobytes())  # GLSL matrices are column-major
            prog["u_proj"].write(proj.T.tobytes())
        self.static_prog["u_states"].write(states.tobytes())
        self.tex.use(0)
        self.static_prog["u_tex"].value = 0
        # closed solids with their back faces (always hidden) culled: a third less to rasterise; then the rest
        one_sided, two_sided = self._visible_runs(pose, k, width, height)
        ctx.enable(moderngl.CULL_FACE)
        ctx.front_face, ctx.cull_face = "ccw", "back"
        for first, count in one_sided:
            self.static_vao.render(moderngl.TRIANGLES, vertices=count, first=first)
        ctx.disable(moderngl.CULL_FACE)
        for first, count in two_sided:
            self.static_vao.render(moderngl.TRIANGLES, vertices=count, first=first)
        if pedestrians is not None and len(pedestrians.heading):
            inst = pedestrians.packed()
            # draw only people in front of the camera and within the fog's reach, and of those, the ones whose
            # bounding sphere reaches into the view (the others would not colour a pixel)
            rel = inst[:, :3] - pose[:3, 3]
            fwd = rel @ pose[:3, 2]
            keep = (fwd > -1.0) & (np.linalg.norm(rel[:, :2], axis=1) < 150.0)
            keep &= _spheres_in_view(inst[:, :3], inst[:, 6], pose, k, width, height)
            inst = inst[keep][: self.max_peds]
            if len(inst):
                self.inst_vbo.write(np.ascontiguousarray(inst).tobytes())
                self.ped_vao.render(moderngl.TRIANGLES, instances=len(inst))
        # the sky last, on the far plane: only pixels nothing else covered run its shader
        ctx.depth_func = "<="
        self.sky_prog["u_c2w"].write(np.ascontiguousarray(pose[:3, :3].T, dtype=np.float32).tobytes())
        self.sky_prog["u_k"].value = (k.fx, k.fy, k.cx, k.cy)
        self.sky_prog["u_size"].value = (float(width), float(height))
        self.sky_vao.render(moderngl.TRIANGLES)
        ctx.depth_func = "<"
        self._last_fbo = fbo

    def _read_fbo(self, what: str):
        if self._last_fbo is None:
            raise RuntimeError(f"render a frame before asking for its {what}")
        return self._last_fbo

    def read(self) -> np.ndarray:
        """RGB (H, W, 3) uint8 of the last submitted frame, top row first (waits for the rasteriser)."""
        fbo = self._read_fbo("pixels")
        w, h = fbo.size
        if self._rgb_buf is None or len(self._rgb_buf) != w * h * 3:
            self._rgb_buf = bytearray(w * h * 3)
        with self.ctx:
            fbo.read_into(self._rgb_buf, components=3, alignment=1)
        frame = np.frombuffer(self._rgb_buf, np.uint8).reshape(h, w, 3)[::-1]
        return self._last_lens.warp(frame) if self._last_lens is not None else frame.copy()

    def depth_window(self) -> np.ndarray:
        """The depth buffer of the last frame: window values in [0, 1], (H, W) float32, top row first.
        `citywalker.sim.annotate.WindowDepth` turns it into metric depth where it is looked at."""
        fbo = self._read_fbo("depth")
        w, h = fbo.size
        buf = np.empty((h, w), np.float32)
        with self.ctx:
            fbo.read_into(buf, components=1, attachment=-1, dtype="f4", alignment=1)
        return self._last_lens.warp(buf[::-1], nearest=True) if self._last_lens is not None else buf[::-1]

    def depth(self) -> np.ndarray:
        """Metric depth z (H, W) along the optical axis of the last rendered frame, top row first."""
        return depth_from_buffer(self.depth_window())

    def release(self) -> None:
        self.ctx.release()
