"""Pictures of samples for people: the cloud projected into the image by the GT pose."""

from __future__ import annotations

import os


from .geometry import projected_cloud
from .sample import Sample
from .segment.visualize import draw_graph


def render_sample(sample: Sample, out: str | os.PathLike, max_points: int = 50000) -> None:
    """Write a PNG: the image, and the image with the visible cloud projected by the GT pose coloured
    by depth; plus the segment panels when the sample carries 2D/3D segments."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = 3 if sample.seg2d is not None and sample.seg3d is not None else 2
    fig, axes = plt.subplots(1, panels, figsize=(6 * panels, 4.8), squeeze=False)
    axes = axes[0]
    axes[0].imshow(sample.image)
    axes[0].set_title(f"{sample.sample_id}  ({sample.width}x{sample.height})", fontsize=9)
    uv, z, _ = projected_cloud(sample, max_points)
    axes[1].imshow(sample.image.mean(axis=2), cmap="gray", alpha=0.5)
    scatter = axes[1].scatter(uv[:, 0], uv[:, 1], c=z, s=1.2, cmap="turbo", linewidths=0)
    fig.colorbar(scatter, ax=axes[1], fraction=0.035, label="depth (m)")
    axes[1].set_title(f"cloud by GT pose: {len(uv)} visible points, overlap {sample.overlap:.2f}", fontsize=9)
    if panels == 3:
        draw_graph(axes[2], sample, max_points=max_points)
    for ax in axes:
        ax.set_xlim(-0.5, sample.width - 0.5)
        ax.set_ylim(sample.height - 0.5, -0.5)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
