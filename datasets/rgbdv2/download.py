"""Where this dataset's raw files come from (`i2pbench download`): declarations only, their
shapes are in `i2pbench.download.spec`; every URL is the official address, with where it was taken from."""

from __future__ import annotations

from i2pbench.download.spec import Archive, OpenDataset

# --- Washington RGB-D Scenes Dataset v2 ---------------------------------------------------------
# Official page: https://rgbd-dataset.cs.washington.edu/dataset/rgbd-scenes-v2/ ; its two downloads
# are the archives below (addresses as linked there and used by public scripts).
# rgbd-scenes-v2_imgs.zip holds rgbd-scenes-v2/imgs/scene_XX/NNNNN-{color,depth}.png;
# rgbd-scenes-v2_pc.zip holds rgbd-scenes-v2/pc/XX.{ply,label,pose}.
RGBDV2_BASE = "http://rgbd-dataset.cs.washington.edu/dataset/rgbd-scenes-v2"

SOURCE = OpenDataset(
    name="rgbdv2",
    title="Washington RGB-D Scenes Dataset v2",
    page="https://rgbd-dataset.cs.washington.edu/dataset/rgbd-scenes-v2/",
    licence="academic use (see the official page)",
    archives=(
        Archive(scene="imgs", url=f"{RGBDV2_BASE}/rgbd-scenes-v2_imgs.zip", dest="rgbd-scenes-v2/imgs", content="scene_*"),
        Archive(scene="pc", url=f"{RGBDV2_BASE}/rgbd-scenes-v2_pc.zip", dest="rgbd-scenes-v2/pc", content="*.pose"),
    ),
    whole=(
        "RGB-D Scenes v2 comes as two archives that each hold all 14 scenes (imgs: colour and depth; "
        "pc: poses and scene clouds), and prepare needs both: download without --scenes, then pick "
        "scenes with `i2pbench prepare rgbdv2 --scenes scene_01,...`"
    ),
)
