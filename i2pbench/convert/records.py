"""The records converters and the pipeline pass around: a listed frame (`FrameRef`), a frame that cannot be
used (`FrameError`) and a frame left out (`FrameSkip`), with the skip reasons that mean bad input."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# Skip reasons that mean bad input (`--strict` stops on them); other reasons are filters.
BAD_INPUT = frozenset(
    {"missing_file", "unreadable_file", "missing_pose", "nonfinite_pose", "bad_pose", "unreadable_image", "image_size", "depth_size",
     "no_depth", "empty_fragment", "truncated_file", "corrupt_scan"}
)


class FrameError(Exception):
    """A frame cannot be used: `reason` is a short code (see BAD_INPUT), `path` the offending file."""

    def __init__(self, reason: str, path: str | Path | None, detail: str = ""):
        super().__init__(f"{path}: {reason}: {detail}")
        self.reason, self.path, self.detail = reason, None if path is None else str(path), detail

    def __reduce__(self):  # picklable across worker processes despite the three-argument constructor
        return (FrameError, (self.reason, self.path, self.detail))


@dataclass(frozen=True)
class FrameRef:
    """A frame of a sequence as listed, before anything is decoded: `files` maps roles to paths and
    `info` holds what the listing already knows (a pose line, a timestamp)."""

    scene: str
    sequence: str
    frame: int
    files: dict[str, str] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def path(self) -> str | None:
        """The file that names this frame in logs (its colour image when known)."""
        return self.files.get("image") or next(iter(self.files.values()), None)


@dataclass(frozen=True)
class FrameSkip:
    """A frame that was left out, with the reason code and the file to blame."""

    scene: str
    sequence: str
    frame: int
    path: str | None
    reason: str
    detail: str = ""

    @property
    def bad_input(self) -> bool:
        return self.reason in BAD_INPUT

    def message(self) -> str:
        return f"{self.scene}/{self.sequence} frame {self.frame} ({self.path}): {self.reason}: {self.detail}"
