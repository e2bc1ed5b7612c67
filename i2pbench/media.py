"""How a sample's media columns (image, depth, seg2d) are encoded: a module of its own, free of numpy and
pyarrow, so that the CLI can show the choices and defaults without importing the format."""

from __future__ import annotations

from dataclasses import dataclass

from .config import check_choice

MEDIA_COLUMNS = ("image", "depth", "seg2d")

# How an image / depth / label map is stored in its binary column, and the column's Parquet compression.
#   png: 8-bit RGB or 16-bit grey PNG (the only encoding of format_version 1);
#   source: the raw dataset file's own bytes (PNG or JPEG) when the stored array is exactly that file
#     decoded, else PNG;
#   raw, raw-lz4, raw-zstd: the pixels as is (C order, HxWx3 uint8 RGB or HxW little-endian uint16),
#     with no, LZ4 or zstd level-1 page compression.
MEDIA_ENCODINGS = {"png": "NONE", "source": "NONE", "raw": "NONE", "raw-lz4": "LZ4", "raw-zstd": "ZSTD"}
ENCODED_MEDIA = ("png", "source")  # decoded by an image codec; the others are raw pixels


@dataclass(frozen=True)
class MediaEncoding:
    """The encodings of a sample table's media: `image` for the colour image, `depth` for the depth map
    and the seg2d label map (both 16-bit single-channel). Defaults measured on real images (docs/format.md)."""

    image: str = "raw-lz4"
    depth: str = "raw-zstd"

    def __post_init__(self) -> None:
        check_choice("image encoding", self.image, tuple(MEDIA_ENCODINGS))
        check_choice("depth encoding", self.depth, tuple(MEDIA_ENCODINGS))

    def of(self, column: str) -> str:
        """The encoding of a media column (`image`, `depth` or `seg2d`)."""
        return self.image if column == "image" else self.depth

    def as_dict(self) -> dict[str, str]:
        return {column: self.of(column) for column in MEDIA_COLUMNS}


PNG_MEDIA = MediaEncoding("png", "png")  # what format_version 1 holds
