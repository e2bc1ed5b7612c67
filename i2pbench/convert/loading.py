"""Loading one frame for a converter's pipeline: decode it (the converter's `load_frame`), check it, resize
it to the stored size and quantise its depth exactly as it will be stored."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from ..frames import RGBDFrame
from ..geometry import is_rigid, resize_image
from .config import PrepareConfig
from .records import FrameError, FrameRef


class FrameSource(Protocol):
    """What loading needs of a converter: its `load_frame` and its stored depth units per metre."""

    depth_scale: float

    def load_frame(self, ref: FrameRef) -> RGBDFrame: ...


@dataclass
class LoadedFrame:
    """A frame ready for fusion and storage: `frame` is resized to the stored size (K updated), its
    `depth_m` is exactly what the stored `depth` (uint16, `depth_scale` units per metre) decodes to."""

    ref: FrameRef
    frame: RGBDFrame
    depth: np.ndarray | None
    depth_scale: float
    resize: dict | None = None
    files: dict = field(default_factory=dict)


def quantise_depth(depth_m: np.ndarray, depth_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """uint16 depth (values past the uint16 range become 0 = missing) and the metres it decodes to."""
    raw = np.round(np.nan_to_num(depth_m, nan=0.0, posinf=0.0, neginf=0.0) * depth_scale)
    raw[(raw < 0) | (raw > 65535)] = 0
    depth = raw.astype(np.uint16)
    return depth, depth.astype(np.float32) / np.float32(depth_scale)


POSE_TOLERANCE = 1e-2


def orthonormalise(T: np.ndarray) -> np.ndarray:
    """T with its rotation replaced by the nearest rotation matrix (SVD). Real trajectories are stored
    with a few 1e-4 of drift from orthonormality (7-Scenes: det(R) = 0.9998), which a GT pose must not keep."""
    U, _, Vt = np.linalg.svd(T[:3, :3])
    out = np.array(T, np.float64)
    out[:3, :3] = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    out[3] = [0.0, 0.0, 0.0, 1.0]
    return out


def checked_pose(T: np.ndarray, path: str | None, where: str = "") -> np.ndarray:
    """A camera-to-world pose re-orthonormalised, after checking that it is finite (else FrameError
    `nonfinite_pose`) and within POSE_TOLERANCE of a rigid transform (else `bad_pose`); `where` says
    which pose of the file (e.g. `line 12`)."""
    T = np.asarray(T, np.float64)
    prefix = f"{where}: " if where else ""
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise FrameError("nonfinite_pose", path, f"{prefix}pose has non-finite values")
    if not is_rigid(T, tol=POSE_TOLERANCE):
        raise FrameError("bad_pose", path, f"{prefix}pose is not a rigid transform (rotation not orthonormal within {POSE_TOLERANCE}, or last row not 0 0 0 1)")
    return orthonormalise(T)


def check_frame(frame: RGBDFrame, path: str | None) -> None:
    """Generic checks of a decoded frame: a finite pose within POSE_TOLERANCE of a rigid transform,
    depth on the colour grid."""
    checked_pose(frame.T_world_cam, frame.files.get("pose", path))
    if frame.image.ndim != 3 or frame.image.shape[2] != 3:
        raise FrameError("unreadable_image", frame.files.get("image", path), f"colour image has shape {frame.image.shape}")
    if frame.depth_m is not None and frame.depth_m.shape != frame.image.shape[:2]:
        raise FrameError(
            "depth_size",
            frame.files.get("depth", path),
            f"depth is {frame.depth_m.shape[1]}x{frame.depth_m.shape[0]}, colour is {frame.image.shape[1]}x{frame.image.shape[0]}",
        )


def load_frame(converter: FrameSource, ref: FrameRef, config: PrepareConfig) -> LoadedFrame:
    """Decode, check and resize one frame to the stored size (K updated); raises FrameError."""
    frame = converter.load_frame(ref)
    check_frame(frame, ref.path)
    h, w = frame.image.shape[:2]
    image, K = resize_image(frame.image, frame.K, config.width, config.height)
    resize = None
    if (w, h) != (config.width, config.height):
        resize = {"from": [w, h], "to": [config.width, config.height], "K_source": np.asarray(frame.K).tolist()}
    depth = depth_m = None
    if frame.depth_m is not None:
        depth_resized, _ = resize_image(frame.depth_m.astype(np.float32), frame.K, config.width, config.height, nearest=True)
        depth, depth_m = quantise_depth(depth_resized, converter.depth_scale)
    frame = replace(frame, image=image, depth_m=depth_m, K=K, T_world_cam=orthonormalise(frame.T_world_cam))
    return LoadedFrame(ref, frame, depth, converter.depth_scale, resize, dict(frame.files))
