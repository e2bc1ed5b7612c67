"""Where this dataset's raw files come from (`i2pbench download`): declarations only, their
shapes are in `i2pbench.download.spec`; every URL is the official address, with where it was taken from."""

from __future__ import annotations

from i2pbench.download.spec import Archive, OpenDataset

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

SOURCE = OpenDataset(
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
