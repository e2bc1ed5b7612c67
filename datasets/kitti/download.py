"""Where this dataset's raw files come from (`i2pbench download`): declarations only, their
shapes are in `i2pbench.download.spec`; every URL is the official address, with where it was taken from."""

from __future__ import annotations

from i2pbench.download.spec import LicensedDataset

# --- KITTI odometry (licence agreement) ---------------------------------------------------------
# Steps and archive names from the official odometry page,
# https://www.cvlibs.net/datasets/kitti/eval_odometry.php (download links are sent after registering).
SOURCE = LicensedDataset(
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
