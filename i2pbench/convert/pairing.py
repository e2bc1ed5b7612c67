"""Pairing images with clouds: which frames a task loads, which camera anchors its cloud, which frames
become image samples (the per-frame preparation they share is in `loading`).

- `fragment` (2D3D-MATR): consecutive windows of `fragment_frames` frames; the cloud is fused in the
  coordinates of the window's first valid camera; every `stride`-th frame of the window is an image.
- `single` (the Hg-I2P demo): a window of one frame; its cloud is its own depth, so the GT is the identity.

A converter with another need (e.g. KITTI's window centred on the image) builds `PairingTask`s the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

from .config import PrepareConfig
from .records import FrameRef


@dataclass(frozen=True)
class PairingTask:
    """One unit of work: the frames to load (in order), the index of the anchor among them (None = the
    first frame that loads) and the indices of the frames that become image samples."""

    refs: tuple[FrameRef, ...]
    images: tuple[int, ...]
    anchor: int | None = None

    @property
    def name(self) -> str:
        first = self.refs[0]
        return f"{first.scene}/{first.sequence}/{first.frame}-{self.refs[-1].frame}"


def fragment_tasks(refs: list[FrameRef], fragment_frames: int, stride: int) -> list[PairingTask]:
    """Consecutive, non-overlapping windows of `fragment_frames` frames; images are the frames of each
    window whose position in the sequence is a multiple of `stride`."""
    tasks = []
    for start in range(0, len(refs), fragment_frames):
        window = tuple(refs[start : start + fragment_frames])
        images = tuple(k for k in range(len(window)) if (start + k) % stride == 0)
        tasks.append(PairingTask(window, images, anchor=None))
    return tasks


def single_tasks(refs: list[FrameRef], stride: int) -> list[PairingTask]:
    """One task per `stride`-th frame, the frame being its own anchor and image."""
    return [PairingTask((ref,), (0,), anchor=0) for ref in refs[::stride]]


def make_tasks(refs: list[FrameRef], config: PrepareConfig) -> list[PairingTask]:
    """The tasks of one sequence under the configured pairing."""
    if config.pairing == "single":
        return single_tasks(refs, config.stride)
    return fragment_tasks(refs, config.fragment_frames, config.stride)
