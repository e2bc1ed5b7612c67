"""Where each dataset's raw files come from and how they unpack into the layout `prepare` reads.

Declarations only (`spec.py` holds their shapes): every URL is the dataset's official address, with
a comment saying where it was taken from. No archive here has a published size or checksum, so none
is declared: the first download records its size and SHA-256 next to the archives
(`RAW/downloads/checksums.json`) and later downloads of the same URL are checked against it.
"""

from __future__ import annotations

from .spec import Archive, LicensedDataset, OpenDataset

# --- Microsoft RGB-D Dataset 7-Scenes -------------------------------------------------------------
# Official page: https://www.microsoft.com/en-us/research/project/rgb-d-dataset-7-scenes/ ; its
# per-scene download links are <base>/<scene>.zip with the base below (the same addresses appear in
# hloc's pipelines/7Scenes/README.md and in many public download scripts).
# <scene>.zip holds <scene>/{TrainSplit.txt, TestSplit.txt, seq-XX.zip}; seq-XX.zip holds
# seq-XX/frame-XXXXXX.{color.png, depth.png, pose.txt}.
SEVEN_SCENES_BASE = "http://download.microsoft.com/download/2/8/5/28564B23-0828-408F-8631-23B1EFF1DAC8"
SEVEN_SCENES_SCENES = ("chess", "fire", "heads", "office", "pumpkin", "redkitchen", "stairs")

SEVEN_SCENES = OpenDataset(
    name="7scenes",
    title="Microsoft RGB-D Dataset 7-Scenes",
    page="https://www.microsoft.com/en-us/research/project/rgb-d-dataset-7-scenes/",
    licence="Microsoft Research non-commercial licence (see the official page)",
    archives=tuple(
        Archive(scene=s, url=f"{SEVEN_SCENES_BASE}/{s}.zip", dest=s, content="TrainSplit.txt", nested="seq-*.zip")
        for s in SEVEN_SCENES_SCENES
    ),
)

# --- TUM RGB-D ----------------------------------------------------------------------------------
# Official download page: https://cvg.cit.tum.de/data/datasets/rgbd-dataset/download (formerly
# vision.in.tum.de, which still serves the same paths). Each sequence is one
# https://cvg.cit.tum.de/rgbd/dataset/freiburgN/rgbd_dataset_freiburgN_<name>.tgz holding
# rgbd_dataset_freiburgN_<name>/{rgb.txt, depth.txt, groundtruth.txt, rgb/, depth/, accelerometer.txt}.
# The sequences are the 47 of the page's main table, all with public ground truth (validation and
# calibration sequences are left out), in the page's order.
TUM_BASE = "https://cvg.cit.tum.de/rgbd/dataset"
TUM_SEQUENCES = (
    "freiburg1_xyz", "freiburg1_rpy", "freiburg2_xyz", "freiburg2_rpy",
    "freiburg1_360", "freiburg1_floor", "freiburg1_desk", "freiburg1_desk2", "freiburg1_room",
    "freiburg2_360_hemisphere", "freiburg2_360_kidnap", "freiburg2_desk", "freiburg2_large_no_loop",
    "freiburg2_large_with_loop", "freiburg3_long_office_household",
    "freiburg2_pioneer_360", "freiburg2_pioneer_slam", "freiburg2_pioneer_slam2", "freiburg2_pioneer_slam3",
    "freiburg3_nostructure_notexture_far", "freiburg3_nostructure_notexture_near_withloop",
    "freiburg3_nostructure_texture_far", "freiburg3_nostructure_texture_near_withloop",
    "freiburg3_structure_notexture_far", "freiburg3_structure_notexture_near",
    "freiburg3_structure_texture_far", "freiburg3_structure_texture_near",
    "freiburg2_desk_with_person", "freiburg3_sitting_static", "freiburg3_sitting_xyz",
    "freiburg3_sitting_halfsphere", "freiburg3_sitting_rpy", "freiburg3_walking_static",
    "freiburg3_walking_xyz", "freiburg3_walking_halfsphere", "freiburg3_walking_rpy",
    "freiburg1_plant", "freiburg1_teddy", "freiburg2_coke", "freiburg2_dishes", "freiburg2_flowerbouquet",
    "freiburg2_flowerbouquet_brownbackground", "freiburg2_metallic_sphere", "freiburg2_metallic_sphere2",
    "freiburg3_cabinet", "freiburg3_large_cabinet", "freiburg3_teddy",
)

TUM = OpenDataset(
    name="tum",
    title="TUM RGB-D SLAM Dataset and Benchmark",
    page="https://cvg.cit.tum.de/data/datasets/rgbd-dataset/download",
    licence="CC BY 4.0",
    archives=tuple(
        Archive(
            scene=s,
            url=f"{TUM_BASE}/{s.split('_', 1)[0]}/rgbd_dataset_{s}.tgz",
            dest=f"rgbd_dataset_{s}",
            content="rgb.txt",
        )
        for s in TUM_SEQUENCES
    ),
)

# --- Washington RGB-D Scenes Dataset v2 ---------------------------------------------------------
# Official page: https://rgbd-dataset.cs.washington.edu/dataset/rgbd-scenes-v2/ ; its two downloads
# are the archives below (addresses as linked there and used by public scripts).
# rgbd-scenes-v2_imgs.zip holds rgbd-scenes-v2/imgs/scene_XX/NNNNN-{color,depth}.png;
# rgbd-scenes-v2_pc.zip holds rgbd-scenes-v2/pc/XX.{ply,label,pose}.
RGBDV2_BASE = "http://rgbd-dataset.cs.washington.edu/dataset/rgbd-scenes-v2"

RGBDV2 = OpenDataset(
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

# --- ScanNet v2 (licence agreement) -------------------------------------------------------------
# Steps from the ScanNet repository's README (https://github.com/ScanNet/ScanNet, "ScanNet Data") and
# the download script it hands out; split lists from the same repository, Tasks/Benchmark/.
SCANNET = LicensedDataset(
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

# --- KITTI odometry (licence agreement) ---------------------------------------------------------
# Steps and archive names from the official odometry page,
# https://www.cvlibs.net/datasets/kitti/eval_odometry.php (download links are sent after registering).
KITTI = LicensedDataset(
    name="kitti",
    title="KITTI Vision Benchmark: odometry",
    page="https://www.cvlibs.net/datasets/kitti/eval_odometry.php",
    licence="CC BY-NC-SA 3.0, non-commercial",
    steps=(
        "Open https://www.cvlibs.net/datasets/kitti/eval_odometry.php, register (name, email, affiliation) "
        "and accept the licence: the page then links the archives.",
        "Download data_odometry_color.zip (colour images, 65 GB), data_odometry_velodyne.zip (LiDAR scans, "
        "80 GB), data_odometry_calib.zip (calibration, 1 MB) and data_odometry_poses.zip (ground truth of "
        "sequences 00-10, 4 MB).",
        "Unzip all four into the same folder RAW (each holds dataset/...), data_odometry_calib.zip last and "
        "overwriting: its calib.txt carries Tr (velodyne -> camera 0), which prepare needs.",
    ),
    layout=(
        "RAW/dataset/sequences/00/image_2/000000.png    left colour camera (image_3/: right)",
        "RAW/dataset/sequences/00/velodyne/000000.bin   float32 x y z reflectance",
        "RAW/dataset/sequences/00/calib.txt             P0..P3 and Tr",
        "RAW/dataset/sequences/00/times.txt",
        "RAW/dataset/poses/00.txt                       sequences 00-10 only",
    ),
    prepare="i2pbench prepare kitti --raw RAW --out DATA [--camera left|right]",
)

SOURCES: dict[str, OpenDataset | LicensedDataset] = {s.name: s for s in (SEVEN_SCENES, TUM, RGBDV2, SCANNET, KITTI)}
