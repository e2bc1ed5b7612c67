"""Tiny self-contained I2P samples for tests and examples (a textured box room seen by a pinhole camera).

For realistic raw data in the native dataset layouts use `i2pbench synth`; these samples need no
renderer and build in milliseconds.
"""

from __future__ import annotations

import numpy as np

from .geometry import backproject, invert, make_pose, overlap_ratio, transform
from .sample import Sample

TOY_K = np.array([[525.0, 0.0, 319.5], [0.0, 525.0, 239.5], [0.0, 0.0, 1.0]])


def _room_depth(width: int, height: int, K: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Depth of a back wall tilted about both axes, with a nearer box in front of it."""
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    a, b, c = rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(2.0, 3.0)
    depth = c / np.maximum(1 - a * x - b * y, 0.2)  # plane z = c + a X + b Y
    box = (np.abs(x - rng.uniform(-0.2, 0.2)) < 0.15) & (np.abs(y - rng.uniform(-0.1, 0.1)) < 0.2)
    depth[box] = rng.uniform(1.2, 1.6)
    return depth.astype(np.float32)


def toy_sample(
    seed: int = 0,
    dataset: str = "toy",
    scene: str = "room",
    sequence: str = "seq-01",
    frame: int = 0,
    split: str = "test",
    width: int = 640,
    height: int = 480,
    depth_scale: float = 1000.0,
) -> Sample:
    """A sample whose cloud is the camera's own depth moved into a random cloud frame (known GT pose)."""
    rng = np.random.default_rng(seed)
    K = TOY_K.copy()
    K[0, 2], K[1, 2] = (width - 1) / 2, (height - 1) / 2
    depth_m = _room_depth(width, height, K, rng)
    depth = np.round(depth_m * depth_scale).astype(np.uint16)
    depth_m = depth.astype(np.float32) / depth_scale
    checker = ((np.arange(width)[None, :] // 16 + np.arange(height)[:, None] // 16) % 2).astype(np.uint8)
    image = rng.integers(0, 60, (height, width, 3), dtype=np.uint8) + checker[..., None] * np.array([150, 120, 90], np.uint8)
    cam_points, uv = backproject(depth_m, K)
    colors = image[uv[:, 1].astype(int), uv[:, 0].astype(int)]
    keep = rng.permutation(len(cam_points))[: min(len(cam_points), 20000)]
    cam_points, colors = cam_points[keep], colors[keep]
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    T_cam_from_cloud = make_pose(R, rng.uniform(-1, 1, 3))
    points = transform(invert(T_cam_from_cloud), cam_points.astype(np.float64)).astype(np.float32)
    return Sample(
        dataset=dataset,
        scene=scene,
        sequence=sequence,
        frame=frame,
        split=split,
        image=image,
        intrinsics=K,
        points=points,
        colors=colors,
        T_cam_from_cloud=T_cam_from_cloud,
        depth=depth,
        depth_scale=depth_scale,
        overlap=overlap_ratio(points, T_cam_from_cloud, K, width, height, depth_m),
        source={"generator": "i2pbench.toy", "seed": seed},
    )
