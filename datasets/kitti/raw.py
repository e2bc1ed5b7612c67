"""Reading KITTI odometry raw files: the dataset root, sequences, `calib.txt`, `poses/NN.txt`, velodyne
scans and colour images, each failure naming its file (`FrameError` for a frame, `ConversionError` for a
sequence).

Layout: `[...]/sequences/NN/{image_2|image_3}/NNNNNN.png`, `sequences/NN/velodyne/NNNNNN.bin` (float32
x y z reflectance), `sequences/NN/calib.txt` (P0..P3 3x4 rectified projections, `Tr` velodyne -> rectified
cam0) and `poses/NN.txt` (row-major 3x4, cam0 of frame i -> cam0 of frame 0).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from i2pbench import geometry
from i2pbench.config import ConfigError
from i2pbench.convert import ConversionError, FrameError
from i2pbench.convert.loading import checked_pose
from i2pbench.convert.rawio import read_bytes, read_colour

CAMERAS = {"left": ("image_2", "P2"), "right": ("image_3", "P3")}
LAYOUT = "[...]/sequences/NN/{calib.txt, velodyne/NNNNNN.bin, image_2/NNNNNN.png | image_3/NNNNNN.png} and [...]/poses/NN.txt"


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
        try:
            numbers = np.array(rest.split(), float)
        except ValueError:
            raise ConversionError(f"{path}: {key.strip()} holds something that is not a number") from None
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
    """(N, 4, 4) cam0-to-world poses from `poses/NN.txt` (12 row-major numbers a line), as written: each
    is checked when a frame uses it (`KittiSequence.pose`)."""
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
    (`missing_file`, `unreadable_file` or `corrupt_scan`) naming the file."""
    data = read_bytes(path)
    if len(data) % 16 or not data:
        raise FrameError("corrupt_scan", path, f"{len(data)} bytes is not a positive multiple of 16 (4 float32 a point)")
    points = np.frombuffer(data, "<f4").reshape(-1, 4)[:, :3]
    if not np.isfinite(points).all():
        raise FrameError("corrupt_scan", path, "non-finite coordinates")
    return points


def dataset_roots(raw: str | os.PathLike) -> list[Path]:
    """The folders at or below RAW holding a `sequences/` folder with at least one sequence (a folder with
    `calib.txt`), not looking inside a `sequences/` folder."""
    found = []
    for folder, subdirs, _ in os.walk(raw):
        if "sequences" in subdirs and any((p / "calib.txt").is_file() for p in (Path(folder) / "sequences").iterdir()):
            found.append(Path(folder))
        subdirs[:] = sorted(d for d in subdirs if d != "sequences")
    return found


def dataset_root(raw: str | os.PathLike) -> Path:
    """The one folder holding `sequences/` at or below RAW (e.g. RAW/dataset); ConversionError naming
    what was found when there is none or there are several."""
    roots = dataset_roots(raw)
    if not roots:
        raise ConversionError(f"{raw}: no sequences/ folder at or below it; expected {LAYOUT}")
    if len(roots) > 1:
        raise ConversionError(f"{raw}: several KITTI roots ({', '.join(map(str, roots))}); pass one of them as --raw")
    return roots[0]


def discover_sequences(raw: str | os.PathLike) -> tuple[list[str], dict[str, str]]:
    """Sequence names (folders of sequences/ with a calib.txt and a velodyne/ folder), sorted, and the
    folders of sequences/ left out with why."""
    if not dataset_roots(raw):
        return [], {}
    names, ignored = [], {}
    for folder in sorted(p for p in (dataset_root(raw) / "sequences").iterdir() if p.is_dir()):
        lacks = [name for name, ok in (("calib.txt", (folder / "calib.txt").is_file()), ("velodyne/", (folder / "velodyne").is_dir())) if not ok]
        if lacks:
            ignored[str(folder)] = f"no {' and no '.join(lacks)}"
        else:
            names.append(folder.name)
    return names, ignored


def frame_number(path: Path) -> int | None:
    """NNNNNN of a `NNNNNN.<ext>` frame file, or None."""
    return int(path.stem) if path.stem.isdigit() else None


@dataclass
class KittiSequence:
    """The files of one sequence for one colour camera."""

    name: str
    root: Path
    calib: KittiCalib
    poses: np.ndarray
    pose_file: Path
    image_dir: str
    projection: str

    @classmethod
    def open(cls, raw: str | os.PathLike, name: str, camera: str = "left") -> KittiSequence:
        if camera not in CAMERAS:
            raise ConfigError(f"unknown KITTI camera {camera!r}; choose from {sorted(CAMERAS)}")
        base = dataset_root(raw)
        pose_file = base / "poses" / f"{name}.txt"
        if not pose_file.is_file():
            raise ConversionError(f"{pose_file}: no ground-truth poses for sequence {name}")
        image_dir, projection = CAMERAS[camera]
        root = base / "sequences" / name
        return cls(name, root, read_calib(root / "calib.txt"), read_poses(pose_file), pose_file, image_dir, projection)

    def scan_path(self, frame: int) -> Path:
        return self.root / "velodyne" / f"{frame:06d}.bin"

    def image_path(self, frame: int) -> Path:
        return self.root / self.image_dir / f"{frame:06d}.png"

    def frames(self) -> list[int]:
        """Frame numbers that have a scan or an image of this camera, sorted (a frame lacking one of them
        is listed, and skipped as `missing_file` when it is converted)."""
        numbers = {frame_number(p) for sub in ("velodyne", self.image_dir) for p in (self.root / sub).glob("*.*")}
        numbers.discard(None)
        return sorted(numbers)

    def pose(self, frame: int) -> np.ndarray:
        """The checked, re-orthonormalised cam0-to-world pose of a frame; FrameError (`missing_pose`,
        `nonfinite_pose`, `bad_pose`) naming the poses file and line."""
        if not 0 <= frame < len(self.poses):
            raise FrameError("missing_pose", self.pose_file, f"frame {frame}: the file has {len(self.poses)} poses")
        return checked_pose(self.poses[frame], str(self.pose_file), f"line {frame + 1}")


class FrameCache:
    """Scans, images and checked poses of a sequence read once and reused by the overlapping windows of
    nearby frames (bounded; one per process). A file that cannot be read is remembered with its FrameError."""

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

    def pose(self, frame: int) -> np.ndarray | None:
        """The frame's checked pose, or None when it is missing or not a rigid transform."""
        return self._get("pose", frame, self.sequence.pose)

    def require(self, kind: str, frame: int) -> np.ndarray:
        """The frame's `kind` (scan, image or pose); raises its FrameError when it is unavailable."""
        value = getattr(self, kind)(frame)
        if value is None:
            raise self.errors[(kind, frame)]
        return value
