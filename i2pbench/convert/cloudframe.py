"""The frame a sample's cloud is stored in, chosen so that no GT pose is (near) the identity.

A cloud built in its anchor camera's coordinates gives that image the identity as GT (and `single`
pairing gives it to every image), so a method answering the identity would register them. Instead:

- a dataset whose poses live in a world frame of their own (7-Scenes' scene model, TUM's motion-capture
  frame, ScanNet's scan frame: `Converter.world_is_camera = False`) stores its clouds in that world
  frame, unchanged (its coordinates are metres within a room, exact enough in float32);
- a dataset whose world frame is one of its cameras (RGB-D Scenes v2 and KITTI: the first frame's camera;
  plain RGB-D folders, whose trajectories usually start at the identity or have none) stores each cloud
  in a seeded random frame: X_cloud = R (X_world - c) + t with R uniform over rotations, c the cloud's
  centroid in the world (so large world coordinates, such as KITTI's kilometres, keep their float32
  precision) and t uniform in [-1, 1]^3 metres; the seed comes from the cloud's id and `--seed`;
- and a world-frame cloud any of whose images would still be within `NEAR_IDENTITY` of the identity
  (a camera at the world origin) gets a random frame too.

Every sample records it in `source["cloud_frame"]`: `frame` (`world` or `random`), `world` (what the
dataset's world frame is) and `T_cloud_from_world` (16 numbers, row-major), so X_world =
inv(T_cloud_from_world) X_cloud recovers world coordinates (KITTI with `max_depth_scale`: divide the
points by `source["cloud_scale"]` first).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import invert, is_near_identity, make_pose, seed_for

NEAR_IDENTITY = (5.0, 0.05)  # degrees, metres: a margin well beyond validate's 1 degree and 1 cm
RANDOM_OFFSET_M = 1.0


@dataclass(frozen=True)
class CloudFrame:
    """The transform from the dataset's world frame into a cloud's stored frame, and which kind it is."""

    T_cloud_from_world: np.ndarray
    frame: str  # "world" or "random" (or a converter's own, e.g. KITTI's "camera" / "lidar")
    world: str

    def source(self) -> dict[str, Any]:
        """The `source["cloud_frame"]` record."""
        return {"frame": self.frame, "world": self.world, "T_cloud_from_world": np.asarray(self.T_cloud_from_world, float).reshape(16).tolist()}


def random_frame(centre: np.ndarray, key: str, seed: int) -> np.ndarray:
    """T_cloud_from_world = [R | t - R c]: a seeded uniform rotation about the centre `c`, then an offset
    uniform in [-1, 1]^3 m (the seed from the cloud's `key` and the run's `seed`)."""
    rng = np.random.default_rng(seed_for(f"cloud-frame:{key}", seed))
    R = Rotation.random(random_state=rng).as_matrix()
    t = rng.uniform(-RANDOM_OFFSET_M, RANDOM_OFFSET_M, 3)
    return make_pose(R, t - R @ np.asarray(centre, np.float64))


def choose_cloud_frame(world_is_camera: bool, world: str, centre: np.ndarray, image_poses: Sequence[np.ndarray], key: str, seed: int) -> CloudFrame:
    """The stored frame of a cloud whose centroid in the world is `centre` and whose images have the
    camera-to-world poses `image_poses` (see the module docstring)."""
    if not world_is_camera and not any(is_near_identity(invert(T), *NEAR_IDENTITY) for T in image_poses):
        return CloudFrame(np.eye(4), "world", world)
    return CloudFrame(random_frame(centre, key, seed), "random", world)


def recorded_frame(source: dict[str, Any]) -> np.ndarray | None:
    """T_cloud_from_world recorded in a sample's source, or None (data prepared before it was recorded)."""
    record = source.get("cloud_frame")
    if not isinstance(record, dict) or "T_cloud_from_world" not in record:
        return None
    return np.asarray(record["T_cloud_from_world"], np.float64).reshape(4, 4)
