"""The annotation hook: how `prepare --segmenter NAME` fills `seg2d`, `seg3d` and `edges`.

Contract with the segmentation package (`i2pbench.segment`), which the pipeline does not import: the
caller hands `prepare` an annotator *factory* (`i2pbench.segment.annotator_factory(name)`, a picklable
callable returning an `Annotator`), called once per worker process, so a model is loaded once per process:

    Annotator = Callable[[Sample, Sequence[ContributingFrame]], Sample]

The pipeline calls `annotate(sample, contributing_frames)` in the worker process once per sample, after
the sample is complete (image, depth, K, cloud, GT pose, overlap) and before it is written. The
annotator returns the sample with `seg2d` (HxW uint16, 0 = none), `seg3d` (N int32, -1 = none) and
`edges` (structured `EDGE_DTYPE`) set, and may add `source["segments"]` (how they were made); it must
not change anything else. The contributing frames are every frame whose depth was fused into the cloud
(the window of a fragment, the image itself under `single`), each with its image and depth on the
stored grid and the pose that maps its camera into the cloud's coordinates, which is what SAM3D-style
multi-frame label fusion needs; frames that are themselves image samples of the cloud are `paired`.
A converter that builds its samples itself (`run_task`) supplies them with a method
`contributing_frames(sample, config) -> list[ContributingFrame]` (KITTI: one frame per fused scan, with
no depth and the scan's points as `sensor_points`); `i2pbench segment --raw` calls the same method, so
both give the same segments. Without that method the annotator falls back to the sample's own image.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..sample import Sample


@dataclass(frozen=True)
class ContributingFrame:
    """A frame fused into a sample's cloud: `image` (HxWx3 uint8) and `depth_m` (HxW float32 metres,
    0 = missing, or None) on the stored grid with intrinsics `K`; `T_cloud_cam` maps its camera points
    into the cloud frame (X_cloud = T_cloud_cam X_cam); `files` are its raw files by role (absolute
    paths; the `masks` and `oracle` segmenters find their label files from them); `sensor_points`
    (M,3 float32, cloud coordinates) are the points the frame's own range sensor measured when it has
    no depth image (a LiDAR scan), or None; `paired` marks a frame that is itself an image sample paired
    with this cloud, whose 2D labels therefore do not vote into the cloud's 3D segments (unless the data
    is prepared with `seg3d_own_frame`; see `i2pbench.segment.annotate.voting_frames`)."""

    frame: int
    image: np.ndarray
    depth_m: np.ndarray | None
    K: np.ndarray
    T_cloud_cam: np.ndarray
    files: dict = field(default_factory=dict)
    sensor_points: np.ndarray | None = None
    paired: bool = False


Annotator = Callable[[Sample, Sequence[ContributingFrame]], Sample]
