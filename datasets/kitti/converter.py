"""KITTI odometry -> I2P samples: one colour image against a LiDAR cloud fused from nearby scans.

Native layout (`raw.py`, found at or below RAW): `sequences/NN/{image_2|image_3}/NNNNNN.png`,
`sequences/NN/velodyne/NNNNNN.bin`, `sequences/NN/calib.txt`, `poses/NN.txt`.

The cloud of frame i is built from scans i-k..i+k: scan j is moved into the rectified cam0 frame of
frame i by `inv(pose_i) @ pose_j @ Tr` and cropped to the camera's view (the real image area kept
in the stored image, widened by `fov_margin` pixels, at least `min_depth` in front of the camera); the
union is voxel-downsampled (`--voxel`), capped (`--max-points`) and coloured from the
colour images of the fused frames that see each point (frame i first, then by distance in time);
points no camera saw keep colour 0 and are counted in `source["uncoloured_points"]`. Every pose used
goes through the pipeline's pose check (`convert.loading.checked_pose`): frame i's own pose failing it
skips the frame (`nonfinite_pose`, `bad_pose`, `missing_pose`), a neighbour's leaves its scan out
(`source["missing_scans"]`); a frame with an image but no scan (or the reverse) is skipped as
`missing_file`.

Camera model: P = K [I | t] for the rectified cameras, so K = P[:, :3] and t = K^-1 P[:, 3] is the
camera's offset from cam0. The cloud is stored (`cloud_frame`) in a seeded random frame re-centred on
it (`world`, the default: KITTI's world is cam0 of frame 0, a camera, see `convert.cloudframe`), or in
frame i's rectified cam0 (`camera`: T_cam_from_cloud = [I | t], a pure translation) or velodyne frame
(`lidar`: [I | t] @ Tr). `source["cloud_frame"]["T_cloud_from_world"]` maps world (cam0 of frame 0)
coordinates to the cloud's. The image is centre-cropped / zero-padded to the stored size (640x480) with
the principal point shifted (`geometry.crop_pad`; offsets in `source["crop_pad"]`); `depth` is null.
The overlap counts only points landing on real pixels and uses the voxel-footprint visibility test of
`convert.overlap` (recorded in `source["visibility"]`). The shared `pairing`, `fragment_frames` and
`max_depth` settings do not apply (LiDAR reaches 80 m).

`max_depth_scale` (off by default) multiplies the stored cloud by s = max_depth_scale / (largest point
distance from the cloud origin) and the translation of `T_cam_from_cloud` by the same s, so that
`X_cam * s = R (s X) + s t`: projections are unchanged, and metres are recovered by dividing the points
and the translation by `source["cloud_scale"]` (1.0 when off).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from i2pbench import geometry
from i2pbench.config import ConfigError
from .download import SOURCE
from i2pbench.convert import Converter, FrameError, FrameRef, FrameSkip
from i2pbench.convert.cloud import cap_points, voxel_downsample
from i2pbench.convert.cloudframe import CloudFrame, choose_cloud_frame, recorded_frame
from i2pbench.convert.config import PrepareConfig
from i2pbench.convert.hooks import ContributingFrame
from i2pbench.convert.overlap import overlap, padded_area, visibility_spec
from i2pbench.convert.pairing import PairingTask
from i2pbench.sample import Sample

from .raw import CAMERAS, LAYOUT, FrameCache, KittiSequence, dataset_root, discover_sequences

DATASET = "kitti"
WORLD = "rectified cam0 of the sequence's first frame (KITTI's poses/NN.txt)"
CLOUD_FRAMES = ("world", "camera", "lidar")
# z-buffer splat for the colouring visibility test: 1 px keeps far grazing road points of dense
# fused clouds visible while still hiding points behind nearer surfaces
COLOUR_SPLAT_RADIUS = 1
SPLIT_SCHEMES = {
    # DeepI2P / CorrI2P / CoFiI2P (and the Hg-I2P comparison table that follows them)
    "corri2p": {"train": range(0, 9), "test": range(9, 11)},
    # 2D3D-MATR-style three-way split
    "matr": {"train": range(0, 6), "val": range(6, 8), "test": range(8, 11)},
}


def split_of(sequence: str, scheme: str) -> str:
    """The split of a sequence number under a split scheme (sequences outside it: "test")."""
    if scheme not in SPLIT_SCHEMES:
        raise ConfigError(f"unknown KITTI split scheme {scheme!r}; choose from {sorted(SPLIT_SCHEMES)}")
    if not sequence.isdigit():
        return "test"
    number = int(sequence)
    for split, numbers in SPLIT_SCHEMES[scheme].items():
        if number in numbers:
            return split
    return "test"


@dataclass(frozen=True)
class KittiOptions:
    """fuse_scans: scans fused on each side of the image's own (k; the window is i-k..i+k).
    fov_margin: pixels by which the kept view is wider than the real image area on every side.
    camera: `left` (image_2, P2) or `right` (image_3, P3).
    cloud_frame: `world` (a seeded random frame re-centred on the cloud, so no GT pose is near the
      identity), `camera` (rectified cam0 of the frame) or `lidar` (its velodyne frame).
    max_depth_scale: when set, the cloud is scaled so its farthest point is this far (see the module
      docstring; the factor is `source["cloud_scale"]`).
    min_depth: points nearer than this to the camera (metres, along its axis) are dropped.
    split_scheme: `corri2p` (00-08 train, 09-10 test) or `matr` (00-05 train, 06-07 val, 08-10 test);
      sequences past 10 are "test" (they have no public ground truth anyway)."""

    fuse_scans: int = 5
    fov_margin: float = 40.0
    camera: str = "left"
    cloud_frame: str = "world"
    max_depth_scale: float | None = None
    min_depth: float = 0.5
    split_scheme: str = "corri2p"

    def __post_init__(self):
        if self.fuse_scans < 0 or self.fov_margin < 0:
            raise ConfigError(f"kitti options fuse_scans and fov_margin must be >= 0, got {self.fuse_scans}, {self.fov_margin}")
        if self.camera not in CAMERAS:
            raise ConfigError(f"kitti option camera must be one of {sorted(CAMERAS)}, got {self.camera!r}")
        if self.cloud_frame not in CLOUD_FRAMES:
            raise ConfigError(f"kitti option cloud_frame must be one of {', '.join(CLOUD_FRAMES)}, got {self.cloud_frame!r}")
        if self.max_depth_scale is not None and not self.max_depth_scale > 0:
            raise ConfigError(f"kitti option max_depth_scale must be positive, got {self.max_depth_scale}")
        if self.split_scheme not in SPLIT_SCHEMES:
            raise ConfigError(f"kitti option split_scheme must be one of {sorted(SPLIT_SCHEMES)}, got {self.split_scheme!r}")


def scan_in_view(cache: FrameCache, frame: int, j: int, K: np.ndarray, cam_from_cam0: np.ndarray, box: tuple, min_depth: float) -> np.ndarray | str:
    """The points of scan j inside the view `box` of frame i's camera, in frame i's rectified cam0
    coordinates (scan j moves by inv(pose_i) @ pose_j @ Tr), or the reason code why it is unavailable
    (its scan or its pose)."""
    seq = cache.sequence
    scan, pose_j, pose_i = cache.scan(j), cache.pose(j), cache.require("pose", frame)
    if pose_j is None:
        return cache.errors[("pose", j)].reason
    if scan is None:
        return cache.errors[("scan", j)].reason
    # float64: float32 matmul rounding varies with memory alignment, which would make voxel
    # assignments (and the output) depend on the process that ran the task
    cam = geometry.transform(cam_from_cam0 @ geometry.invert(pose_i) @ pose_j @ seq.calib.Tr, scan.astype(np.float64))
    return geometry.transform(geometry.invert(cam_from_cam0), cam[in_view(cam, K, box, min_depth)])


def fused_scans(cache: FrameCache, frame: int, neighbours: list[int], K: np.ndarray, cam_from_cam0: np.ndarray, box: tuple, min_depth: float) -> tuple[np.ndarray, list[int], dict[int, str]]:
    """The points of the `neighbours`' scans (those readable) inside the view `box` of frame i's camera,
    in frame i's rectified cam0 coordinates (`scan_in_view`). Also returns the frames used and why the
    others were left out."""
    parts, used, missing = [], [], {}
    for j in neighbours:
        part = scan_in_view(cache, frame, j, K, cam_from_cam0, box, min_depth)
        if isinstance(part, str):
            missing[j] = part
            continue
        parts.append(part)
        used.append(j)
    return (np.concatenate(parts) if parts else np.zeros((0, 3))), used, missing


def view_box(width: int, height: int, crop: dict, size: tuple[int, int], margin: float) -> tuple[float, float, float, float]:
    """Source-pixel box (u0, u1, v0, v1) of the real image area that `crop_pad` keeps, widened by `margin`."""
    u0 = max(crop["offset_x"], 0) - 0.5 - margin
    v0 = max(crop["offset_y"], 0) - 0.5 - margin
    u1 = min(crop["offset_x"] + size[0], width) - 0.5 + margin
    v1 = min(crop["offset_y"] + size[1], height) - 0.5 + margin
    return u0, u1, v0, v1


def in_view(points_cam: np.ndarray, K: np.ndarray, box: tuple[float, float, float, float], min_depth: float) -> np.ndarray:
    """Points in front of the camera (z > min_depth) projecting inside the pixel box (u0, u1, v0, v1)."""
    uv, z = geometry.project(points_cam, K)
    u0, u1, v0, v1 = box
    with np.errstate(invalid="ignore"):
        return (z > min_depth) & (uv[:, 0] >= u0) & (uv[:, 0] < u1) & (uv[:, 1] >= v0) & (uv[:, 1] < v1)


def colour_points(cache: FrameCache, frame: int, points: np.ndarray, frames: list[int], K: np.ndarray, cam_from_cam0: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Colours (N,3 uint8) of cloud points (frame-i cam0 coordinates) from the full colour images of
    `frames`, frame i first then by distance in time; each point takes the first image in which it is
    visible (z-buffer test). Returns the colours, the mask of coloured points and the images used."""
    colours = np.zeros((len(points), 3), np.uint8)
    done = np.zeros(len(points), bool)
    used = []
    pose_i = cache.require("pose", frame)
    for j in sorted(frames, key=lambda f: (abs(f - frame), f)):
        if done.all():
            break
        image = cache.image(j)
        if image is None:
            continue
        h, w = image.shape[:2]
        cam = geometry.transform(cam_from_cam0 @ geometry.invert(cache.require("pose", j)) @ pose_i, points)
        visible = geometry.visible_points(cam, K, w, h, splat_radius=COLOUR_SPLAT_RADIUS) & ~done
        if not visible.any():
            continue
        col, row, _ = geometry.pixel_index(geometry.project(cam[visible], K)[0], w, h)
        colours[visible] = image[row, col]
        done |= visible
        used.append(j)
    return colours, done, used


def cloud_frame_of(cache: FrameCache, frame: int, points_cam0: np.ndarray, options: KittiOptions, config: PrepareConfig) -> tuple[CloudFrame, np.ndarray]:
    """The stored frame of frame i's cloud (points in its cam0 coordinates) under `options.cloud_frame`,
    and T_cloud_from_cam0 of frame i."""
    seq, pose_i = cache.sequence, cache.require("pose", frame)
    if options.cloud_frame == "world":
        centre = geometry.transform(pose_i, points_cam0).mean(axis=0)
        _, cam_from_cam0 = seq.calib.camera(seq.projection)
        key = f"{DATASET}/{seq.name}/{frame}"
        stored = choose_cloud_frame(True, WORLD, centre, [pose_i @ geometry.invert(cam_from_cam0)], key, config.seed)
        return stored, stored.T_cloud_from_world @ pose_i
    cloud_from_cam0 = np.eye(4) if options.cloud_frame == "camera" else geometry.invert(seq.calib.Tr)
    return CloudFrame(cloud_from_cam0 @ geometry.invert(pose_i), options.cloud_frame, WORLD), cloud_from_cam0


def scan_frames(cache: FrameCache, sample: Sample, options: KittiOptions, config: PrepareConfig) -> list[ContributingFrame]:
    """The contributing frames of a sample's cloud for the segmentation hook: one per fused scan j
    (`source["fused_scans"]`) whose image and scan read, with its colour image cropped/padded to the
    stored grid (and K to match), no depth, `T_cloud_cam` of camera j (from the recorded
    `T_cloud_from_world`: T_cloud_from_world @ pose_j @ inv(cam_from_cam0), translation times the cloud
    scale), its raw image and scan (absolute paths), as `sensor_points` scan j's points inside frame
    i's view in cloud coordinates (what scan j measured, the LiDAR analogue of a frame's depth), and
    `paired` for the sample's own image (unless `config.seg3d_own_frame`)."""
    seq, frame = cache.sequence, int(sample.frame)
    scale = float(sample.source.get("cloud_scale", 1.0))
    image = cache.require("image", frame)
    pose_i = cache.require("pose", frame)
    K_src, cam_from_cam0 = seq.calib.camera(seq.projection)
    T_cloud_world = recorded_frame(sample.source)
    if T_cloud_world is None:  # data prepared before the cloud frame was recorded: camera or lidar
        legacy = np.eye(4) if sample.source.get("cloud_frame") == "camera" else geometry.invert(seq.calib.Tr)
        T_cloud_world = legacy @ geometry.invert(pose_i)
    size = (config.width, config.height)
    _, K, crop = geometry.crop_pad(image, K_src, *size)
    box = view_box(image.shape[1], image.shape[0], crop, size, options.fov_margin)
    frames = []
    for j in (int(j) for j in sample.source["fused_scans"]):
        image_j = cache.image(j)
        points = scan_in_view(cache, frame, j, K_src, cam_from_cam0, box, options.min_depth)
        if image_j is None or isinstance(points, str):
            continue
        T_cloud_cam = T_cloud_world @ cache.require("pose", j) @ geometry.invert(cam_from_cam0)
        T_cloud_cam[:3, 3] *= scale
        files = {"image": os.path.abspath(seq.image_path(j)), "scan": os.path.abspath(seq.scan_path(j))}
        sensor_points = (geometry.transform(T_cloud_world @ pose_i, points) * scale).astype(np.float32)
        paired = j == frame and not config.seg3d_own_frame
        frames.append(ContributingFrame(j, geometry.crop_pad(image_j, K_src, *size)[0], None, K, T_cloud_cam, files, sensor_points, paired))
    return frames


def build_sample(cache: FrameCache, frame: int, neighbours: list[int], options: KittiOptions, config: PrepareConfig, split: str) -> Sample:
    """The I2P sample of one frame (see the module docstring); raises FrameError when it cannot be built."""
    seq = cache.sequence
    image = cache.require("image", frame)
    cache.require("pose", frame)
    K_src, cam_from_cam0 = seq.calib.camera(seq.projection)
    size = (config.width, config.height)
    stored_image, K, crop = geometry.crop_pad(image, K_src, *size)
    box = view_box(image.shape[1], image.shape[0], crop, size, options.fov_margin)
    points, fused, missing = fused_scans(cache, frame, neighbours, K_src, cam_from_cam0, box, options.min_depth)
    if frame in missing:
        cache.require("scan", frame)
    points, _ = voxel_downsample(points, np.zeros((len(points), 3), np.uint8), config.voxel)
    n_cloud = len(points)
    points, _, _ = cap_points(points, np.zeros((len(points), 3), np.uint8), config.max_points, f"{DATASET}/{seq.name}/{frame}", config.seed)
    if len(points) == 0:
        raise FrameError("empty_fragment", seq.scan_path(frame), "no LiDAR point in the camera's view")
    points = points.astype(np.float64)
    colours, coloured, colour_frames = colour_points(cache, frame, points, fused, K_src, cam_from_cam0)
    stored_frame, cloud_from_cam0 = cloud_frame_of(cache, frame, points, options, config)
    points = geometry.transform(cloud_from_cam0, points)
    cam_from_cloud = cam_from_cam0 @ geometry.invert(cloud_from_cam0)
    scale = 1.0
    if options.max_depth_scale is not None:
        scale = float(options.max_depth_scale / np.linalg.norm(points, axis=1).max())
        points = points * scale
        cam_from_cloud[:3, 3] *= scale
    points = points.astype(np.float32)
    area, footprint = padded_area(crop, *size), config.voxel * scale
    source = {
        "raw_files": {"image": str(seq.image_path(frame)), "scan": str(seq.scan_path(frame)), "calib": str(seq.root / "calib.txt")},
        "camera": options.camera,
        "projection": seq.projection,
        "cloud_frame": stored_frame.source(),
        "fused_scans": fused,
        "missing_scans": {str(j): reason for j, reason in missing.items()},
        "colour_frames": colour_frames,
        "uncoloured_points": int((~coloured).sum()),
        "cloud_points_before_cap": n_cloud,
        "crop_pad": crop,
        "cloud_scale": scale,
        "fov_margin": options.fov_margin,
        "visibility": visibility_spec(area, footprint),
    }
    return Sample(
        dataset=DATASET,
        scene=seq.name,
        sequence=seq.image_dir,
        frame=frame,
        split=split,
        image=stored_image,
        intrinsics=K,
        points=points,
        colors=colours,
        T_cam_from_cloud=cam_from_cloud,
        depth=None,
        overlap=overlap(points, cam_from_cloud, K, *size, area=area, footprint_m=footprint),
        source=source,
    )


class KittiConverter(Converter):
    """KITTI odometry sequences with ground truth; one sample per (every `stride`-th) frame, whose cloud
    is fused from the LiDAR scans around it (see the module docstring)."""

    name = DATASET
    download = SOURCE
    Options = KittiOptions
    layout = LAYOUT
    world = WORLD

    def discover_scenes(self) -> list[str]:
        return discover_sequences(self.raw_root)[0]

    def ignored(self) -> dict[str, str]:
        return discover_sequences(self.raw_root)[1]

    def hints(self, scene: str) -> list[str]:
        """The other camera, when this one's image folder is missing or empty and the other's is not."""
        folder = dataset_root(self.raw_root) / "sequences" / scene
        mine = CAMERAS[self.options.camera][0]
        other = next(c for c in CAMERAS if c != self.options.camera)
        has = {d: (folder / d).is_dir() and any((folder / d).glob("*.png")) for d in (mine, CAMERAS[other][0])}
        if not has[mine] and has[CAMERAS[other][0]]:
            return [f"sequence {scene} has no {mine}/ images but has {CAMERAS[other][0]}/: use --camera {other}"]
        return []

    def scene_sequences(self, scene: str) -> list[str]:
        return [CAMERAS[self.options.camera][0]]

    def split_of(self, scene: str, sequence: str) -> str:
        return split_of(scene, self.options.split_scheme)

    def frame_cache(self, scene: str) -> FrameCache:
        """The opened sequence with its scan/image cache (calibration and poses read once per process,
        one sequence at a time so memory stays bounded)."""
        caches = self.__dict__.setdefault("_caches", {})
        if scene not in caches:
            seq = KittiSequence.open(self.raw_root, scene, self.options.camera)
            caches.clear()
            caches[scene] = FrameCache(seq, capacity=6 * self.options.fuse_scans + 12)
        return caches[scene]

    def frame_refs(self, scene: str, sequence: str) -> list[FrameRef]:
        seq = self.frame_cache(scene).sequence
        return [FrameRef(scene, sequence, f, {"image": str(seq.image_path(f)), "scan": str(seq.scan_path(f))}) for f in seq.frames()]

    def contributing_frames(self, sample: Sample, config: PrepareConfig) -> list[ContributingFrame]:
        """The frames of the scans fused into a sample's cloud (`scan_frames`), for `prepare --segmenter`
        and `segment --raw` alike; raises KeyError when `source` lacks them."""
        return scan_frames(self.frame_cache(sample.scene), sample, self.options, config)

    def make_tasks(self, refs: list[FrameRef], config: PrepareConfig) -> list[PairingTask]:
        """One task per `stride`-th frame: the frames within `fuse_scans` of it, anchored on it."""
        k = self.options.fuse_scans
        frames = np.array([r.frame for r in refs])  # sorted
        tasks = []
        for position in range(0, len(refs), config.stride):
            first = int(np.searchsorted(frames, frames[position] - k, side="left"))
            last = int(np.searchsorted(frames, frames[position] + k, side="right"))
            tasks.append(PairingTask(tuple(refs[first:last]), (position - first,), position - first))
        return tasks

    def run_task(self, task: PairingTask, config: PrepareConfig) -> tuple[list[Sample], list[FrameSkip]]:
        """The sample of the task's anchor frame, or the skip saying why it could not be built."""
        ref = task.refs[task.anchor]
        cache = self.frame_cache(ref.scene)
        try:
            sample = build_sample(cache, ref.frame, [r.frame for r in task.refs], self.options, config, self.split_of(ref.scene, ref.sequence))
        except FrameError as exc:
            return [], [FrameSkip(ref.scene, ref.sequence, ref.frame, exc.path, exc.reason, exc.detail)]
        sample.source["raw_files"] = {role: os.path.relpath(p, self.raw_root) for role, p in sample.source["raw_files"].items()}
        if sample.overlap < config.min_overlap:
            return [], [FrameSkip(ref.scene, ref.sequence, ref.frame, ref.path, "low_overlap", f"overlap {sample.overlap:.3f} < {config.min_overlap}")]
        return [sample], []
