"""TUM RGB-D: `rgbd_dataset_freiburgN_<name>/{rgb/<ts>.png, depth/<ts>.png, rgb.txt, depth.txt,
groundtruth.txt}`.

Colour and depth are associated one to one by nearest timestamp within 0.02 s. The ground truth
(`timestamp tx ty tz qx qy qz qw`, scalar last, camera-to-world, ~100 Hz) is interpolated at each colour
timestamp between the two poses that bracket it (linear for the position, slerp for the rotation); a
frame without a pose on both sides within `max_pose_gap` (default 0.02 s) is skipped as `missing_pose`,
one without depth within 0.02 s as `no_depth`. Depth is registered to colour, metres = value / 5000.
Intrinsics come from the `freiburgN` part of the folder name, or from the `camera` option (required
when the name has none); the fr1/fr2 images are undistorted to the pinhole model with their published
distortion (option `undistort`). TUM has no I2P training split: every sequence goes to `split`
(default `test`, as in Hg-I2P's generalisation test).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from i2pbench.config import ConfigError, check_choice
from .download import SOURCE
from i2pbench.convert import ConversionError, Converter, FrameError, FrameRef
from i2pbench.convert.rawio import pose_from_quaternion, read_colour, read_depth
from i2pbench.format import SPLITS
from i2pbench.frames import RGBDFrame

MAX_DT = 0.02
# fx fy cx cy and (k1 k2 p1 p2 k3) per Freiburg camera (TUM's published calibration).
INTRINSICS = {
    1: ((517.3, 516.5, 318.6, 255.3), (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    2: ((520.9, 521.0, 325.1, 249.7), (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    3: ((535.4, 539.2, 320.1, 247.6), None),
}
DEFAULT_INTRINSICS = ((525.0, 525.0, 319.5, 239.5), None)
FREIBURG = re.compile(r"freiburg(\d)")
CAMERAS = ("auto", "fr1", "fr2", "fr3", "default")


def read_file_list(path: Path) -> tuple[np.ndarray, list[str]]:
    """Timestamps and file names of a TUM `rgb.txt`/`depth.txt` (`#` lines are comments)."""
    stamps, names = [], []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.split()
        try:
            stamps.append(float(fields[0]))
            names.append(fields[1])
        except (ValueError, IndexError):
            raise ConversionError(f"{path}:{number}: expected 'timestamp filename', got {line!r}") from None
    return np.array(stamps, np.float64), names


def read_groundtruth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps (N) and `tx ty tz qx qy qz qw` rows (Nx7) of a TUM groundtruth.txt."""
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            raise ConversionError(f"{path}:{number}: not numbers: {line!r}") from None
        if len(values) != 8:
            raise ConversionError(f"{path}:{number}: {len(values)} values, expected 8 (timestamp tx ty tz qx qy qz qw)")
        rows.append(values)
    table = np.array(rows, np.float64).reshape(-1, 8)
    return table[:, 0], table[:, 1:]


def interpolate_poses(query: np.ndarray, stamps: np.ndarray, rows: np.ndarray, max_gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Poses `tx ty tz qx qy qz qw` (Nx7) at the query times, interpolated between the two ground-truth
    rows (sorted `stamps`) that bracket each (position linearly, rotation by slerp), and the bracketing
    stamps (Nx2). A query without a row on both sides within `max_gap` gets NaN stamps and pose; one
    whose bracket holds a non-finite or zero quaternion gets a NaN pose (skipped as `nonfinite_pose`)."""
    n = len(query)
    poses, brackets = np.full((n, 7), np.nan), np.full((n, 2), np.nan)
    if len(stamps) == 0:
        return poses, brackets
    right = np.searchsorted(stamps, query, side="left")
    exact = (right < len(stamps)) & (stamps[np.minimum(right, len(stamps) - 1)] == query)
    left = np.where(exact, right, right - 1)
    ok = (left >= 0) & (right < len(stamps))
    left, right = np.clip(left, 0, len(stamps) - 1), np.clip(right, 0, len(stamps) - 1)
    ok &= (query - stamps[left] <= max_gap) & (stamps[right] - query <= max_gap)
    q = rows[:, 3:]
    good_rows = np.isfinite(rows).all(axis=1) & (np.linalg.norm(np.nan_to_num(q), axis=1) > 1e-9)
    use = np.flatnonzero(ok & good_rows[left] & good_rows[right])
    brackets[ok] = np.stack([stamps[left[ok]], stamps[right[ok]]], axis=1)
    if len(use):
        a, b = left[use], right[use]
        span = stamps[b] - stamps[a]
        alpha = np.divide(query[use] - stamps[a], span, out=np.zeros(len(use)), where=span > 0)[:, None]
        r0, r1 = Rotation.from_quat(q[a]), Rotation.from_quat(q[b])
        rotation = r0 * Rotation.from_rotvec(alpha * (r0.inv() * r1).as_rotvec())
        poses[use] = np.hstack([rows[a, :3] + alpha * (rows[b, :3] - rows[a, :3]), rotation.as_quat()])
    return poses, brackets


def nearest(query: np.ndarray, stamps: np.ndarray, max_dt: float) -> np.ndarray:
    """Index of the nearest stamp (sorted) for each query, -1 when none is within max_dt."""
    if len(stamps) == 0:
        return np.full(len(query), -1)
    right = np.clip(np.searchsorted(stamps, query), 0, len(stamps) - 1)
    left = np.clip(right - 1, 0, len(stamps) - 1)
    best = np.where(np.abs(stamps[left] - query) <= np.abs(stamps[right] - query), left, right)
    return np.where(np.abs(stamps[best] - query) <= max_dt, best, -1)


def associate(a: np.ndarray, b: np.ndarray, max_dt: float) -> np.ndarray:
    """One-to-one association of stamps `a` with sorted stamps `b`: for each a, the index into b or -1.
    Candidate pairs (each a with its two neighbours in b) are taken closest first, each stamp once."""
    right = np.clip(np.searchsorted(b, a), 0, max(len(b) - 1, 0))
    cand_a = np.concatenate([np.arange(len(a))] * 2)
    cand_b = np.concatenate([np.clip(right - 1, 0, None), right]) if len(b) else np.empty(0, int)
    out = np.full(len(a), -1)
    if len(b) == 0:
        return out
    dt = np.abs(a[cand_a] - b[cand_b])
    used_b = set()
    for k in np.argsort(dt, kind="stable"):
        i, j = cand_a[k], cand_b[k]
        if dt[k] > max_dt:
            break
        if out[i] < 0 and j not in used_b:
            out[i] = j
            used_b.add(j)
    return out


@dataclass(frozen=True)
class TumOptions:
    """undistort: remap fr1/fr2 colour (bilinear) and depth (nearest) to the pinhole model.
    split: the split every TUM sequence goes to.
    camera: `auto` (from `freiburgN` in the folder name, which must then hold one), `fr1`, `fr2`, `fr3`
      or `default` (525/525/319.5/239.5, no distortion).
    max_pose_gap: a frame is skipped as missing_pose unless ground-truth poses lie on both sides of its
      timestamp within this many seconds (the pose is interpolated between them).
    train_frames: 0 = every sequence whole in `split`; N > 0 = one real sequence that trains and tests:
      its first N colour frames become the sequence `train` (train split), the rest the sequence `test`
      (test split), so no fragment mixes frames of both."""

    undistort: bool = True
    split: str = "test"
    camera: str = "auto"
    max_pose_gap: float = MAX_DT
    train_frames: int = 0

    def __post_init__(self):
        check_choice("tum option split", self.split, SPLITS)
        check_choice("tum option camera", self.camera, CAMERAS)
        if not self.max_pose_gap > 0:
            raise ConfigError(f"tum option max_pose_gap must be positive, got {self.max_pose_gap}")
        if self.train_frames < 0:
            raise ConfigError(f"tum option train_frames must be >= 0, got {self.train_frames}")


FRAME_RANGE_SPLITS = ("train", "test")  # sequence names (= their splits) under the train_frames option


class TUM(Converter):
    name = "tum"
    scene_label = "fr{n}"
    download = SOURCE
    depth_scale = 5000.0
    Options = TumOptions
    layout = "rgbd_dataset_freiburgN_<name>/{rgb.txt, depth.txt, groundtruth.txt, rgb/<timestamp>.png, depth/<timestamp>.png}"
    world = "the motion-capture frame of TUM's ground truth"
    world_is_camera = False

    @cached_property
    def scene_dirs(self) -> dict[str, Path]:
        """Scene name (folder name without `rgbd_dataset_`) -> folder holding rgb.txt and depth.txt; two
        folders giving one name raise ConversionError naming both."""
        found: dict[str, Path] = {}
        for folder, subdirs, files in os.walk(self.raw_root):
            subdirs[:] = sorted(d for d in subdirs if d not in ("rgb", "depth"))
            if "rgb.txt" in files and "depth.txt" in files:
                name = Path(os.path.abspath(folder)).name.removeprefix("rgbd_dataset_")
                if name in found:
                    raise ConversionError(f"two TUM sequences are named {name!r}: {found[name]} and {folder}; convert them into separate --out roots")
                found[name] = Path(folder)
        return dict(sorted(found.items()))

    def discover_scenes(self) -> list[str]:
        return list(self.scene_dirs)

    def scene_sequences(self, scene: str) -> list[str]:
        self.camera(scene)  # an unknown camera stops the run here, before anything is written
        return list(FRAME_RANGE_SPLITS) if self.options.train_frames else [scene]

    def split_of(self, scene: str, sequence: str) -> str:
        return sequence if self.options.train_frames else self.options.split

    def camera(self, scene: str) -> tuple[np.ndarray, np.ndarray | None]:
        """K and distortion coefficients (None = none) of a sequence: the `camera` option, or `freiburgN`
        in its folder name; ConversionError when neither says which camera it is."""
        folder = self.scene_dirs[scene]
        if self.options.camera == "auto":
            match = FREIBURG.search(Path(os.path.abspath(folder)).name)
            if match is None or int(match.group(1)) not in INTRINSICS:
                raise ConversionError(
                    f"{folder}: the folder name names no Freiburg camera (freiburg1/2/3), so its intrinsics are unknown: "
                    "pass --camera fr1, fr2, fr3 or default (525/525/319.5/239.5, no distortion)"
                )
            (fx, fy, cx, cy), dist = INTRINSICS[int(match.group(1))]
        else:
            (fx, fy, cx, cy), dist = DEFAULT_INTRINSICS if self.options.camera == "default" else INTRINSICS[int(self.options.camera[2])]
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return K, (None if dist is None or not self.options.undistort else np.array(dist))

    def frame_refs(self, scene: str, sequence: str) -> list[FrameRef]:
        folder = self.scene_dirs[scene]
        rgb_t, rgb_files = read_file_list(folder / "rgb.txt")
        depth_t, depth_files = read_file_list(folder / "depth.txt")
        order = np.argsort(depth_t, kind="stable")
        match_depth = associate(rgb_t, depth_t[order], MAX_DT)
        gt_path = folder / "groundtruth.txt"
        gt_t, gt = read_groundtruth(gt_path) if gt_path.exists() else (np.empty(0), np.empty((0, 7)))
        gt_order = np.argsort(gt_t, kind="stable")
        poses, brackets = interpolate_poses(rgb_t, gt_t[gt_order], gt[gt_order], self.options.max_pose_gap)
        refs = []
        for i, (stamp, name) in enumerate(zip(rgb_t, rgb_files)):
            files = {"image": str(folder / name), "pose": str(gt_path)}
            info = {"timestamp": float(stamp), "pose": None, "depth_timestamp": None}
            if match_depth[i] >= 0:
                j = order[match_depth[i]]
                files["depth"] = str(folder / depth_files[j])
                info["depth_timestamp"] = float(depth_t[j])
            if np.isfinite(brackets[i]).all():
                info["pose"] = poses[i].tolist()
                info["pose_timestamps"] = brackets[i].tolist()
            refs.append(FrameRef(scene, sequence, i, files, info))
        if self.options.train_frames:  # the sequence's frame range (module option train_frames)
            first = sequence == FRAME_RANGE_SPLITS[0]
            refs = [ref for ref in refs if (ref.frame < self.options.train_frames) == first]
        return refs

    @staticmethod
    def _undistort_maps(K: np.ndarray, dist: np.ndarray, width: int, height: int):
        return cv2.initUndistortRectifyMap(K, dist, None, K, (width, height), cv2.CV_32FC1)

    def media_sources(self, ref: FrameRef, frame: RGBDFrame) -> dict[str, str]:
        """Raw files that decode to exactly the frame's arrays (`source` encoding): colour and depth,
        unless they were undistorted."""
        return {} if frame.extra["undistorted"] else {"image": ref.files["image"], "depth": ref.files["depth"]}

    def load_frame(self, ref: FrameRef) -> RGBDFrame:
        if "depth" not in ref.files:
            raise FrameError("no_depth", ref.files["image"], f"no depth frame within {MAX_DT} s of {ref.info['timestamp']:.6f}")
        if ref.info["pose"] is None:
            gap = self.options.max_pose_gap
            raise FrameError("missing_pose", ref.files["pose"], f"no ground truth within {gap} s on both sides of {ref.info['timestamp']:.6f}")
        image = read_colour(ref.files["image"])
        depth_m = (read_depth(ref.files["depth"]) / self.depth_scale).astype(np.float32)
        if depth_m.shape != image.shape[:2]:
            raise FrameError("depth_size", ref.files["depth"], f"depth is {depth_m.shape[::-1]}, colour is {image.shape[1::-1]}")
        K, dist = self.camera(ref.scene)
        extra = {"timestamps": {k: ref.info[k] for k in ("depth_timestamp", "pose_timestamps")}, "undistorted": dist is not None}
        if dist is not None:
            map_x, map_y = self._undistort_maps(K, dist, image.shape[1], image.shape[0])
            image = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR)
            depth_m = cv2.remap(depth_m, map_x, map_y, cv2.INTER_NEAREST)
        pose = np.array(ref.info["pose"])
        T = pose_from_quaternion(pose[:3], pose[3:], scalar_first=False)
        return RGBDFrame(ref.sequence, ref.frame, image, depth_m, K, T, dict(ref.files), ref.info["timestamp"], extra)
