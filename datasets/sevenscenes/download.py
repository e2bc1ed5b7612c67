"""Where this dataset's raw files come from (`i2pbench download`): declarations only, their
shapes are in `i2pbench.download.spec`; every URL is the official address, with where it was taken from."""

from __future__ import annotations

from i2pbench.download.spec import Archive, OpenDataset

# --- Microsoft RGB-D Dataset 7-Scenes -------------------------------------------------------------
# Official page: https://www.microsoft.com/en-us/research/project/rgb-d-dataset-7-scenes/ ; its
# per-scene download links are <base>/<scene>.zip with the base below (the same addresses appear in
# hloc's pipelines/7Scenes/README.md and in many public download scripts).
# <scene>.zip holds <scene>/{TrainSplit.txt, TestSplit.txt, seq-XX.zip}; seq-XX.zip holds
# seq-XX/frame-XXXXXX.{color.png, depth.png, pose.txt}.
SEVEN_SCENES_BASE = "http://download.microsoft.com/download/2/8/5/28564B23-0828-408F-8631-23B1EFF1DAC8"
SEVEN_SCENES_SCENES = ("chess", "fire", "heads", "office", "pumpkin", "redkitchen", "stairs")

SOURCE = OpenDataset(
    name="7scenes",
    title="Microsoft RGB-D Dataset 7-Scenes",
    page="https://www.microsoft.com/en-us/research/project/rgb-d-dataset-7-scenes/",
    licence="Microsoft Research non-commercial licence (see the official page)",
    archives=tuple(
        Archive(scene=s, url=f"{SEVEN_SCENES_BASE}/{s}.zip", dest=s, content="TrainSplit.txt", nested="seq-*.zip")
        for s in SEVEN_SCENES_SCENES
    ),
)
