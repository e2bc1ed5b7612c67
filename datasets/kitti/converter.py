"""KITTI odometry -> I2P samples: one colour image against a LiDAR cloud fused from nearby scans.

Native layout: `sequences/NN/{image_2|image_3}/NNNNNN.png`, `sequences/NN/velodyne/NNNNNN.bin`
(float32 x y z reflectance), `sequences/NN/calib.txt` (P0..P3 3x4 rectified projections, `Tr` velodyne
-> rectified cam0) and `poses/NN.txt` (row-major 3x4, cam0 of frame i -> cam0 of frame 0).

The cloud of frame i is built from scans i-k..i+k: scan j is moved into the rectified cam0 frame of
frame i by `inv(pose_i) @ pose_j @ Tr` and cropped to the camera's view (the real image area kept
in the stored image, widened by `fov_margin` pixels, at least `min_depth` in front of the camera); the
union is voxel-downsampled (`--voxel`), capped (`--max-points`) and coloured from the
colour images of the fused frames that see each point (frame i first, then by distance in time);
points no camera saw keep colour 0 and are counted in `source["uncoloured_points"]`.

Camera model: P = K [I | t] for the rectified cameras, so K = P[:, :3] and t = K^-1 P[:, 3] is the
camera's offset from cam0; `T_cam_from_cloud` = [I | t] in the default `cloud_frame="camera"` (cloud in
frame-i cam0 coordinates) or [I | t] @ Tr with `cloud_frame="lidar"` (cloud in frame-i velodyne
coordinates). The image is centre-cropped / zero-padded to the stored size (640x480) with the
principal point shifted (`geometry.crop_pad`; offsets in `source["crop_pad"]`); `depth` is null.
The shared `pairing`, `fragment_frames` and `max_depth` settings do not apply (LiDAR reaches 80 m).

`max_depth_scale` (off by default) multiplies the stored cloud by s = max_depth_scale / (largest point
distance from the cloud origin) and the translation of `T_cam_from_cloud` by the same s, so that
`X_cam * s = R (s X) + s t`: projections are unchanged, and metres are recovered by dividing the points
and the translation by `source["cloud_scale"]` (1.0 when off).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from i2pbench import geometry
from i2pbench.config import ConfigError
from .download import SOURCE
from i2pbench.convert import ConversionError, Converter, FrameError, FrameRef, FrameSkip
from i2pbench.convert.cloud import cap_points, voxel_downsample
from i2pbench.convert.config import PrepareConfig
from i2pbench.convert.hooks import ContributingFrame
from i2pbench.convert.pairing import PairingTask
from i2pbench.convert.rawio import read_colour
from i2pbench.sample import Sample

DATASET = "kitti"
# z-buffer splat for the colouring visibility test: 1 px keeps far grazing road points of dense
# fused clouds visible while still hiding points behind nearer surfaces
COLOUR_SPLAT_RADIUS = 1
CAMERAS = {"left": ("image_2", "P2"), "right": ("image_3", "P3")}
SPLIT_SCHEMES = {
    # DeepI2P / CorrI2P / CoFiI2P (and the Hg-I2P comparison table that follows them)
    "corri2p": {"train": range(0, 9), "test": range(9, 11)},
    # 2D3D-MATR-style three-way split
    "matr": {"train": range(0, 6), "val": range(6, 8), "test": range(8, 11)},
}


@dataclass(frozen=True)
class KittiCalib:
    """The projections P0..P3 (3x4) and Tr (4x4, velodyne -> rectified cam0) of a sequence."""

    P: dict[str, np.ndarray]
    Tr: np.ndarray

    def camera(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """K (3x3) and T_cam_from_cam0 (4x4, a pure translation) of projection `name` (e.g. "P2")."""
        P = self.P[name]
        K = P[:, :3].copy()
        t = np.linalg.solve(K, P[:, 3])
        return K, geometry.make_pose(np.eye(3), t)


def read_calib(path: str | os.PathLike) -> KittiCalib:
    """Parse `calib.txt` (`KEY: 12 numbers` lines; `Tr` or `Tr_velo_to_cam`)."""
    path = Path(path)
    values: dict[str, np.ndarray] = {}
    for line in path.read_text().splitlines():
        if ":" not in line:
            continue
        key, rest = line.split(":", 1)
        numbers = np.array(rest.split(), float)
        if numbers.size != 12:
            raise ConversionError(f"{path}: {key.strip()} has {numbers.size} numbers, expected 12")
        values[key.strip()] = numbers.reshape(3, 4)
    tr = values.get("Tr", values.get("Tr_velo_to_cam"))
    missing = [k for k in ("P0", "P2", "P3") if k not in values] + ([] if tr is not None else ["Tr"])
    if missing:
        raise ConversionError(f"{path}: missing {', '.join(missing)}")
    Tr = np.vstack([tr, [0, 0, 0, 1]])
    return KittiCalib({k: v for k, v in values.items() if k.startswith("P")}, Tr)


def read_poses(path: str | os.PathLike) -> np.ndarray:
    """(N, 4, 4) cam0-to-world poses from `poses/NN.txt` (12 row-major numbers a line)."""
    path = Path(path)
    try:
        rows = np.loadtxt(path, ndmin=2)
    except ValueError as exc:
        raise ConversionError(f"{path}: {exc}") from None
    if rows.shape[1] != 12:
        raise ConversionError(f"{path}: {rows.shape[1]} numbers a line, expected 12")
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :] = rows.reshape(-1, 3, 4)
    return poses


def read_scan(path: str | os.PathLike) -> np.ndarray:
    """(N, 3) float32 velodyne points of a `.bin` scan (reflectance dropped); raises FrameError
    (`missing_file` or `corrupt_scan`) naming the file."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise FrameError("missing_file", path, "scan does not exist") from None
    if size % 16 or size == 0:
        raise FrameError("corrupt_scan", path, f"{size} bytes is not a positive multiple of 16 (4 float32 a point)")
    points = np.fromfile(path, "<f4").reshape(-1, 4)[:, :3]
    if not np.isfinite(points).all():
        raise FrameError("corrupt_scan", path, "non-finite coordinates")
    return points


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


def dataset_root(raw: str | os.PathLike) -> Path:
    """The folder holding `sequences/` (RAW itself or RAW/dataset)."""
    raw = Path(raw)
    for candidate in (raw, raw / "dataset"):
        if (candidate / "sequences").is_dir():
            return candidate
    raise ConversionError(f"{raw}: no sequences/ folder (expected RAW/sequences/NN or RAW/dataset/sequences/NN)")


def discover_sequences(raw: str | os.PathLike) -> list[str]:
    """Sequence names (folders of sequences/ with a calib.txt and a velodyne/ folder), sorted."""
    root = dataset_root(raw)
    return sorted(p.name for p in (root / "sequences").iterdir() if (p / "calib.txt").is_file() and (p / "velodyne").is_dir())


@dataclass
class KittiSequence:
    """The files of one sequence for one colour camera."""

    name: str
    root: Path
    calib: KittiCalib
    poses: np.ndarray
    image_dir: str
    projection: str

    @classmethod
    def open(cls, raw: str | os.PathLike, name: str, camera: str = "left") -> "KittiSequence":
        if camera not in CAMERAS:
            raise ConfigError(f"unknown KITTI camera {camera!r}; choose from {sorted(CAMERAS)}")
        base = dataset_root(raw)
        pose_file = base / "poses" / f"{name}.txt"
        if not pose_file.is_file():
            raise ConversionError(f"{pose_file}: no ground-truth poses for sequence {name}")
        image_dir, projection = CAMERAS[camera]
        return cls(name, base / "sequences" / name, read_calib(base / "sequences" / name / "calib.txt"), read_poses(pose_file), image_dir, projection)

    def scan_path(self, frame: int) -> Path:
        return self.root / "velodyne" / f"{frame:06d}.bin"

    def image_path(self, frame: int) -> Path:
        return self.root / self.image_dir / f"{frame:06d}.png"

    def frames(self) -> list[int]:
        """Frame numbers that have a scan file, sorted."""
        return sorted(int(p.stem) for p in (self.root / "velodyne").glob("*.bin") if p.stem.isdigit())


class FrameCache:
    """Scans and images of a sequence read once and reused by the overlapping windows of nearby frames
    (bounded; one per process). A file that cannot be read is remembered with its FrameError."""

    def __init__(self, sequence: KittiSequence, capacity: int = 32):
        self.sequence = sequence
        self.capacity = capacity
        self._items: dict[tuple[str, int], np.ndarray] = {}
        self.errors: dict[tuple[str, int], FrameError] = {}

    def _get(self, kind: str, frame: int, load) -> np.ndarray | None:
        key = (kind, frame)
        if key in self.errors:
            return None
        if key not in self._items:
            try:
                value = load(frame)
            except FrameError as exc:
                self.errors[key] = exc
                return None
            if len(self._items) >= self.capacity:
                self._items.pop(next(iter(self._items)))
            self._items[key] = value
        return self._items[key]

    def scan(self, frame: int) -> np.ndarray | None:
        """The frame's scan, or None when it is missing or corrupt (the FrameError is in `errors`)."""
        return self._get("scan", frame, lambda f: read_scan(self.sequence.scan_path(f)))

    def image(self, frame: int) -> np.ndarray | None:
        """The frame's colour image, or None when it is missing or unreadable."""
        return self._get("image", frame, lambda f: read_colour(self.sequence.image_path(f)))


@dataclass(frozen=True)
class KittiOptions:
    """fuse_scans: scans fused on each side of the image's own (k; the window is i-k..i+k).
    fov_margin: pixels by which the kept view is wider than the stored image on every side.
    camera: `left` (image_2, P2) or `right` (image_3, P3).
    cloud_frame: `camera` (rectified cam0 of the frame) or `lidar` (its velodyne frame).
    max_depth_scale: when set, the cloud is scaled so its farthest point is this far (see the module
      docstring; the factor is `source["cloud_scale"]`).
    min_depth: points nearer than this to the camera (metres, along its axis) are dropped.
    split_scheme: `corri2p` (00-08 train, 09-10 test) or `matr` (00-05 train, 06-07 val, 08-10 test);
      sequences past 10 are "test" (they have no public ground truth anyway)."""

    fuse_scans: int = 5
    fov_margin: float = 40.0
    camera: str = "left"
    cloud_frame: str = "camera"
    max_depth_scale: float | None = None
    min_depth: float = 0.5
    split_scheme: str = "corri2p"

    def __post_init__(self):
        if self.fuse_scans < 0 or self.fov_margin < 0:
            raise ConfigError(f"kitti options fuse_scans and fov_margin must be >= 0, got {self.fuse_scans}, {self.fov_margin}")
        if self.camera not in CAMERAS:
            raise ConfigError(f"kitti option camera must be one of {sorted(CAMERAS)}, got {self.camera!r}")
        if self.cloud_frame not in ("camera", "lidar"):
            raise ConfigError(f"kitti option cloud_frame must be camera or lidar, got {self.cloud_frame!r}")
        if self.max_depth_scale is not None and not self.max_depth_scale > 0:
            raise ConfigError(f"kitti option max_depth_scale must be positive, got {self.max_depth_scale}")
        if self.split_scheme not in SPLIT_SCHEMES:
            raise ConfigError(f"kitti option split_scheme must be one of {sorted(SPLIT_SCHEMES)}, got {self.split_scheme!r}")


def scan_in_view(cache: FrameCache, frame: int, j: int, K: np.ndarray, cam_from_cam0: np.ndarray, box: tuple, min_depth: float) -> np.ndarray | str:
    """The points of scan j inside the view `box` of frame i's camera, in frame i's rectified cam0
    coordinates (scan j moves by inv(pose_i) @ pose_j @ Tr), or the reason code why it is unavailable."""
    seq = cache.sequence
    if j >= len(seq.poses):
        return "missing_pose"
    scan = cache.scan(j)
    if scan is None:
        return cache.errors[("scan", j)].reason
    # float64: float32 matmul rounding varies with memory alignment, which would make voxel
    # assignments (and the output) depend on the process that ran the task
    cam = geometry.transform(cam_from_cam0 @ geometry.invert(seq.poses[frame]) @ seq.poses[j] @ seq.calib.Tr, scan.astype(np.float64))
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
    seq = cache.sequence
    colours = np.zeros((len(points), 3), np.uint8)
    done = np.zeros(len(points), bool)
    used = []
    for j in sorted(frames, key=lambda f: (abs(f - frame), f)):
        if done.all():
            break
        image = cache.image(j)
        if image is None:
            continue
        h, w = image.shape[:2]
        cam = geometry.transform(cam_from_cam0 @ geometry.invert(seq.poses[j]) @ seq.poses[frame], points)
        visible = geometry.visible_points(cam, K, w, h, splat_radius=COLOUR_SPLAT_RADIUS) & ~done
        if not visible.any():
            continue
        col, row, _ = geometry.pixel_index(geometry.project(cam[visible], K)[0], w, h)
        colours[visible] = image[row, col]
        done |= visible
        used.append(j)
    return colours, done, used


def scan_frames(cache: FrameCache, frame: int, scans: list[int], options: KittiOptions, config: PrepareConfig, scale: float) -> list[ContributingFrame]:
    """The contributing frames of frame i's cloud for the segmentation hook: one per fused scan j whose
    image and scan read, with its colour image cropped/padded to the stored grid (and K to match), no
    depth, `T_cloud_cam` of camera j (cam0_i <- cam0_j is inv(pose_i) @ pose_j; translation times the
    cloud scale), its raw image and scan (absolute paths), and as `sensor_points` scan j's points inside
    frame i's view in cloud coordinates (what scan j measured, the LiDAR analogue of a frame's depth)."""
    seq = cache.sequence
    image = cache.image(frame)
    if image is None:
        raise cache.errors[("image", frame)]
    K_src, cam_from_cam0 = seq.calib.camera(seq.projection)
    size = (config.width, config.height)
    _, K, crop = geometry.crop_pad(image, K_src, *size)
    box = view_box(image.shape[1], image.shape[0], crop, size, options.fov_margin)
    cloud_from_cam0 = np.eye(4) if options.cloud_frame == "camera" else geometry.invert(seq.calib.Tr)
    frames = []
    for j in scans:
        image_j = cache.image(j)
        points = scan_in_view(cache, frame, j, K_src, cam_from_cam0, box, options.min_depth)
        if image_j is None or isinstance(points, str):
            continue
        T_cloud_cam = cloud_from_cam0 @ geometry.invert(seq.poses[frame]) @ seq.poses[j] @ geometry.invert(cam_from_cam0)
        T_cloud_cam[:3, 3] *= scale
        files = {"image": os.path.abspath(seq.image_path(j)), "scan": os.path.abspath(seq.scan_path(j))}
        sensor_points = (geometry.transform(cloud_from_cam0, points) * scale).astype(np.float32)
        frames.append(ContributingFrame(j, geometry.crop_pad(image_j, K_src, *size)[0], None, K, T_cloud_cam, files, sensor_points))
    return frames


def build_sample(cache: FrameCache, frame: int, neighbours: list[int], options: KittiOptions, config: PrepareConfig, split: str) -> Sample:
    """The I2P sample of one frame (see the module docstring); raises FrameError when it cannot be built."""
    seq = cache.sequence
    image = cache.image(frame)
    if image is None:
        raise cache.errors[("image", frame)]
    if frame >= len(seq.poses):
        raise FrameError("missing_pose", seq.root.parent.parent / "poses" / f"{seq.name}.txt", f"frame {frame}: only {len(seq.poses)} poses")
    K_src, cam_from_cam0 = seq.calib.camera(seq.projection)
    size = (config.width, config.height)
    stored_image, K, crop = geometry.crop_pad(image, K_src, *size)
    box = view_box(image.shape[1], image.shape[0], crop, size, options.fov_margin)
    points, fused, missing = fused_scans(cache, frame, neighbours, K_src, cam_from_cam0, box, options.min_depth)
    if frame in missing:
        raise cache.errors[("scan", frame)]
    points, _ = voxel_downsample(points, np.zeros((len(points), 3), np.uint8), config.voxel)
    n_cloud = len(points)
    points, _, _ = cap_points(points, np.zeros((len(points), 3), np.uint8), config.max_points, f"{DATASET}/{seq.name}/{frame}", config.seed)
    if len(points) == 0:
        raise FrameError("empty_fragment", seq.scan_path(frame), "no LiDAR point in the camera's view")
    points = points.astype(np.float64)
    colours, coloured, colour_frames = colour_points(cache, frame, points, fused, K_src, cam_from_cam0)
    cam_from_cloud = cam_from_cam0.copy()
    if options.cloud_frame == "lidar":
        points = geometry.transform(geometry.invert(seq.calib.Tr), points)
        cam_from_cloud = cam_from_cam0 @ seq.calib.Tr
    scale = 1.0
    if options.max_depth_scale is not None:
        scale = float(options.max_depth_scale / np.linalg.norm(points, axis=1).max())
        points = points * scale
        cam_from_cloud[:3, 3] *= scale
    points = points.astype(np.float32)
    source = {
        "raw_files": {"image": str(seq.image_path(frame)), "scan": str(seq.scan_path(frame)), "calib": str(seq.root / "calib.txt")},
        "camera": options.camera,
        "projection": seq.projection,
        "cloud_frame": options.cloud_frame,
        "fused_scans": fused,
        "missing_scans": {str(j): reason for j, reason in missing.items()},
        "colour_frames": colour_frames,
        "uncoloured_points": int((~coloured).sum()),
        "cloud_points_before_cap": n_cloud,
        "crop_pad": crop,
        "cloud_scale": scale,
        "fov_margin": options.fov_margin,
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
        overlap=geometry.overlap_ratio(points, cam_from_cloud, K, *size),
        source=source,
    )


class KittiConverter(Converter):
    """KITTI odometry sequences with ground truth; one sample per (every `stride`-th) frame, whose cloud
    is fused from the LiDAR scans around it (see the module docstring)."""

    name = DATASET
    download = SOURCE
    version = "1"
    Options = KittiOptions

    def discover_scenes(self) -> list[str]:
        return discover_sequences(self.raw_root)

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
            caches[scene] = FrameCache(seq, capacity=4 * self.options.fuse_scans + 8)
        return caches[scene]

    def frame_refs(self, scene: str, sequence: str) -> list[FrameRef]:
        seq = self.frame_cache(scene).sequence
        return [FrameRef(scene, sequence, f, {"image": str(seq.image_path(f)), "scan": str(seq.scan_path(f))}) for f in seq.frames()]

    def contributing_frames(self, sample: Sample, config: PrepareConfig) -> list[ContributingFrame]:
        """The frames of the scans fused into a sample's cloud (`source["fused_scans"]`, `scan_frames`),
        for `prepare --segmenter` and `segment --raw` alike; raises KeyError when `source` lacks them."""
        scans = [int(j) for j in sample.source["fused_scans"]]
        scale = float(sample.source.get("cloud_scale", 1.0))
        return scan_frames(self.frame_cache(sample.scene), int(sample.frame), scans, self.options, config, scale)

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
