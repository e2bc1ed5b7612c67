"""Configuration of a `prepare` run: one dataclass with strict keys, stored with every part."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from ..config import ConfigError, check_choice, from_mapping, parse_assignments
from ..format import MediaEncoding

PAIRINGS = ("fragment", "single")


def parse_options(dataset: str, pairs: list[str]) -> dict[str, Any]:
    """Dataset options from `KEY=VALUE` strings (VALUE a TOML literal such as `false` or `2.5`, else a
    plain string); the converter checks keys and types against its Options dataclass."""
    return parse_assignments([f"{dataset}.{pair}" for pair in pairs], "--option").get(dataset, {})


@dataclass(frozen=True)
class PrepareConfig:
    """Parameters shared by every converter.

    pairing: `fragment` (2D3D-MATR: the cloud is fused from `fragment_frames` consecutive depth frames in
      the coordinates of the window's first valid camera, and every `stride`-th frame of the window whose
      overlap is at least `min_overlap` becomes an image paired with it) or `single` (the cloud is the image's
      own depth, the GT pose is the identity: a protocol must perturb the prior or the answer leaks).
    fragment_frames: depth frames fused into one fragment cloud.
    stride: only every `stride`-th frame of a sequence becomes an image sample (fusion uses every frame).
    voxel: voxel size in metres of the downsampled cloud (colours averaged per voxel).
    max_points: cap on the cloud size, enforced by a subsample seeded from the cloud's id and `seed`.
    min_overlap: minimum fraction of the cloud's points visible in a paired image.
    max_depth: depth beyond this (metres) is not fused into clouds (2D3D-MATR limits depth to 6 m).
    width: the stored image width (images are resized to it, K updated).
    height: the stored image height.
    seed: seed of the point cap subsample.
    strict: stop at the first bad frame and write nothing for its scene.
    segmenter: name of a segmenter that fills seg2d/seg3d/edges (see `i2pbench.convert.hooks`), or none.
    seg3d_own_frame: let an image's own 2D labels vote into the 3D segments of the cloud it is paired
      with (the old behaviour: 2D and 3D boundaries then coincide under the GT pose). Off by default: 3D
      segments come from the fragment's other frames, as with FastSAM on the query and SAM3D on the map.
    image_encoding: how the image is stored (see `i2pbench.format.MEDIA_ENCODINGS`; `source` keeps the raw
      file's bytes where the converter says they are exactly the stored array).
    depth_encoding: how the depth and seg2d maps are stored (as `image_encoding`).
    """

    pairing: Literal["fragment", "single"] = "fragment"
    fragment_frames: int = 25
    stride: int = 1
    voxel: float = 0.015
    max_points: int = 300_000
    min_overlap: float = 0.3
    max_depth: float = 6.0
    width: int = 640
    height: int = 480
    seed: int = 0
    strict: bool = False
    segmenter: str | None = None
    seg3d_own_frame: bool = False
    image_encoding: str = MediaEncoding.image
    depth_encoding: str = MediaEncoding.depth

    def __post_init__(self):
        check_choice("pairing", self.pairing, PAIRINGS)
        MediaEncoding(self.image_encoding, self.depth_encoding)  # ConfigError for an unknown encoding
        for name in ("fragment_frames", "stride", "max_points", "width", "height"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1, got {getattr(self, name)}")
        if not self.voxel > 0 or not self.max_depth > 0:
            raise ConfigError(f"voxel and max_depth must be positive, got {self.voxel} and {self.max_depth}")
        if not 0 <= self.min_overlap <= 1:
            raise ConfigError(f"min_overlap must lie in [0, 1], got {self.min_overlap}")

    @property
    def media(self) -> MediaEncoding:
        """The media encodings of the written sample tables."""
        return MediaEncoding(self.image_encoding, self.depth_encoding)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> PrepareConfig:
        """Build from a dict with strict keys and checked types (ConfigError names the key)."""
        return from_mapping(cls, values, "prepare config")

    def parameters(self) -> dict[str, Any]:
        """The parameters that change the written samples (stored in the manifest and part metadata).

        `strict` only changes how the run goes, not what it writes, so it is left out (as is the executor,
        which is not part of this config): a rerun with another worker count resumes the same dataset.
        """
        values = dataclasses.asdict(self)
        values.pop("strict")
        if values["pairing"] == "single":
            values.pop("fragment_frames")
        if values["segmenter"] is None:
            values.pop("seg3d_own_frame")
        return values
