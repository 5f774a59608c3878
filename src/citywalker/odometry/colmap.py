"""The `pycolmap` backend: incremental structure-from-motion (COLMAP) over a clip's frames, CPU.

Slower than `opencv` and usually more accurate (SIFT features, global bundle adjustment). Frames are written to a
temporary folder (memory stays bounded), matched sequentially, and mapped with the given intrinsics held fixed.
The largest reconstruction gives the poses; runs of frames it could not register split the trajectory into
segments (`unregistered`), and other reconstructions are not merged (no common scale).
Install with `pip install citywalker[colmap]`.
"""

from __future__ import annotations

import importlib.util
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.geometry import invert_pose
from citywalker.odometry.base import (
    BackendUnavailable,
    ClipSpan,
    OdometryBackend,
    OdometryResult,
    TrackedSegment,
    register_backend,
)


@dataclass
class PycolmapConfig:
    """Parameters of the pycolmap backend.

    Attributes:
        overlap: sequential matching: each frame is matched with this many following frames.
        max_image_size: frames are scaled down to at most this many pixels on their longer side.
        threads: CPU threads of feature extraction, matching and mapping.
        min_segment_poses: runs of registered frames shorter than this are dropped.
    """

    overlap: int = 10
    max_image_size: int = 1280
    threads: int = 1
    min_segment_poses: int = 3


@register_backend("pycolmap", config=PycolmapConfig)
class PycolmapBackend(OdometryBackend):
    """COLMAP incremental mapping through pycolmap."""

    gray = True

    def __init__(self, config: PycolmapConfig | None = None):
        if importlib.util.find_spec("pycolmap") is None:
            raise BackendUnavailable("the pycolmap backend needs pycolmap: pip install citywalker[colmap]")
        super().__init__(config or PycolmapConfig())
        self.max_width = self.config.max_image_size

    def run(self, frames: Iterable[tuple[float, np.ndarray]], intrinsics: Intrinsics, clip: ClipSpan) -> OdometryResult:
        import cv2
        import pycolmap

        with tempfile.TemporaryDirectory(prefix="citywalker-colmap-") as tmp:
            root = Path(tmp)
            images = root / "images"
            images.mkdir()
            times = []
            for i, (t, img) in enumerate(frames):
                cv2.imwrite(str(images / f"{i:06d}.png"), img)
                times.append(t)
            stats: dict[str, Any] = {"frames": len(times)}
            if len(times) < 2:
                return OdometryResult([], stats)
            db = root / "database.db"
            reader = pycolmap.ImageReaderOptions()
            reader.camera_model = "PINHOLE"
            reader.camera_params = f"{intrinsics.fx},{intrinsics.fy},{intrinsics.cx},{intrinsics.cy}"
            extraction = pycolmap.FeatureExtractionOptions()
            extraction.num_threads = self.config.threads
            extraction.max_image_size = self.config.max_image_size
            pycolmap.extract_features(
                db,
                images,
                camera_mode=pycolmap.CameraMode.SINGLE,
                reader_options=reader,
                extraction_options=extraction,
                device=pycolmap.Device.cpu,
            )
            pairing = pycolmap.SequentialPairingOptions()
            pairing.overlap = self.config.overlap
            pycolmap.match_sequential(db, pairing_options=pairing, device=pycolmap.Device.cpu)
            opts = pycolmap.IncrementalPipelineOptions()
            opts.ba_refine_focal_length = False
            opts.ba_refine_principal_point = False
            opts.ba_refine_extra_params = False
            opts.num_threads = self.config.threads
            recs = pycolmap.incremental_mapping(db, images, root / "sparse", options=opts)
            if not recs:
                return OdometryResult([], stats | {"reason": "no reconstruction"})
            best = max(recs.values(), key=lambda r: r.num_reg_images())
            poses: dict[int, np.ndarray] = {}
            for image in best.images.values():
                if not image.has_pose:
                    continue
                cfw = image.cam_from_world() if callable(image.cam_from_world) else image.cam_from_world
                m = np.eye(4)
                m[:3, :4] = cfw.matrix()
                poses[int(Path(image.name).stem)] = invert_pose(m)
        stats |= {"registered": len(poses), "reconstructions": len(recs), "points": best.num_points3D()}
        return OdometryResult(self._segments(times, poses), stats)

    def _segments(self, times: list[float], poses: dict[int, np.ndarray]) -> list[TrackedSegment]:
        segs, run = [], []
        for i in range(len(times) + 1):
            if i < len(times) and i in poses:
                run.append(i)
                continue
            if len(run) >= self.config.min_segment_poses:
                reason = "end" if i == len(times) else "unregistered"
                segs.append(
                    TrackedSegment(np.array([times[j] for j in run]), np.array([poses[j] for j in run]), reason)
                )
            run = []
        return segs
