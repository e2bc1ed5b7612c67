"""Where this dataset's raw files come from (`i2pbench download`): declarations only, their
shapes are in `i2pbench.download.spec`; every URL is the official address, with where it was taken from."""

from __future__ import annotations

from i2pbench.download.spec import LicensedDataset

# --- ScanNet v2 (licence agreement) -------------------------------------------------------------
# Steps from the ScanNet repository's README (https://github.com/ScanNet/ScanNet, "ScanNet Data") and
# the download script it hands out; split lists from the same repository, Tasks/Benchmark/.
SOURCE = LicensedDataset(
    name="scannet",
    title="ScanNet v2",
    page="http://www.scan-net.org/",
    licence="ScanNet Terms of Use, non-commercial research and education",
    steps=(
        "Fill out the ScanNet Terms of Use (http://kaldir.vc.in.tum.de/scannet/ScanNet_TOS.pdf) with your "
        "institutional email address and send it to scannet@googlegroups.com (see "
        "https://github.com/ScanNet/ScanNet#scannet-data); the answer can take up to a week.",
        "The answer links the download script download-scannet.py. Fetch the raw stream of each scene you "
        "need, e.g. `python download-scannet.py -o RAW --id scene0707_00 --type .sens` (without --id: every "
        "scene, about 1.2 TB for all file types).",
        "The script writes RAW/scans/<scene>/ and, for the official test scenes (scene0707_00 and up), "
        "RAW/scans_test/<scene>/: point --raw at the folder holding the scenes you want.",
        "Optional, for the official splits: scannetv2_train.txt, scannetv2_val.txt and scannetv2_test.txt "
        "from https://github.com/ScanNet/ScanNet/tree/master/Tasks/Benchmark, passed with --split-dir.",
    ),
    layout=(
        "RAW/scans/scene0000_00/scene0000_00.sens      raw stream (read directly, no export needed)",
        "RAW/scans/scene0000_01/scene0000_01.sens",
        "  or a SensReader export per scene:",
        "RAW/scans/<scene>/color/<i>.jpg, depth/<i>.png, pose/<i>.txt,",
        "RAW/scans/<scene>/intrinsic/{intrinsic,extrinsic}_{color,depth}.txt",
    ),
    prepare="i2pbench prepare scannet --raw RAW/scans --out DATA [--split-dir SPLITS] [--scenes scene0707_00,...]",
)
