"""Settings of the synthetic generator: scene sizes, camera paths, sensors and render options.

Build one with `SynthConfig()` (the defaults), `synth_config_from(mapping)` (strict keys: an unknown
key raises ConfigError naming it) or `synth_config_from_file(path)` (a TOML table of the same keys).
Native image sizes and intrinsics are NOT settings: they are the datasets' own (see the writers).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from ..config import ConfigError, from_mapping, load_toml


@dataclass(frozen=True)
class SynthConfig:
    """Every knob of `synthesize`; units are metres, degrees and frames."""

    # Indoor room (a box, floor at z = 0) and the objects standing in it.
    room_size_min: tuple[float, float, float] = (3.5, 3.5, 2.5)
    room_size_max: tuple[float, float, float] = (5.5, 5.5, 3.0)
    objects_min: int = 8
    objects_max: int = 12
    object_clearance_m: float = 0.9  # no object closer than this to the room centre (camera zone)
    # Hand-held camera: a slow loop around the room centre, looking left and right, with jitter.
    camera_height_m: float = 1.45
    path_radius_m: float = 0.35
    path_period_frames: float = 150.0
    look_amplitude_deg: float = 55.0
    look_period_frames: float = 100.0
    pitch_deg: float = -26.0
    jitter_deg: float = 0.4
    jitter_m: float = 0.006
    # 7-Scenes: sequences per scene (odd-numbered ones go to TestSplit.txt, the others to TrainSplit.txt).
    sequences_per_scene: int = 2
    # TUM: frame period (a synthetic sequence is sampled like every 3rd frame of a 30 Hz capture).
    tum_frame_period_s: float = 0.1
    # ScanNet: frames whose exported pose is all `-inf` (tracking lost), per scene; never frame 0.
    scannet_lost_frames: int = 2
    # Depth sensors: readings beyond this range are invalid; pixels at depth jumps are dropped.
    depth_max_m: float = 6.5
    depth_edge_jump_m: float = 0.12
    # Shading: colour = texture * (ambient + (1 - ambient) * |cos(incidence)|).
    shading_ambient: float = 0.55
    # Street (KITTI): road along +x, buildings both sides; ego vehicle drives ~1 m per frame.
    street_step_m: float = 1.0
    street_margin_m: float = 90.0
    lane_offset_m: float = -1.3
    lane_sway_m: float = 0.3
    cars_per_100m: float = 6.0
    poles_per_100m: float = 5.0
    # Spinning LiDAR (HDL-64-like): 64 beams, elevations in two linear blocks, full turn per scan.
    lidar_azimuth_steps: int = 1800
    lidar_min_range_m: float = 1.5
    lidar_max_range_m: float = 120.0
    lidar_height_m: float = 1.73

    def __post_init__(self) -> None:
        checks = {
            "objects_min <= objects_max": 1 <= self.objects_min <= self.objects_max,
            "room_size_min <= room_size_max": all(0 < a <= b for a, b in zip(self.room_size_min, self.room_size_max)),
            "sequences_per_scene >= 1": self.sequences_per_scene >= 1,
            "scannet_lost_frames >= 0": self.scannet_lost_frames >= 0,
            "0 < depth_max_m <= 6.5535 (RGB-D v2 stores value = 10000 * metres in uint16)": 0 < self.depth_max_m <= 6.5535,
            "0 <= shading_ambient <= 1": 0 <= self.shading_ambient <= 1,
            "tum_frame_period_s > 0.04 (rgb/depth offsets of up to 0.015 s must not collide)": self.tum_frame_period_s > 0.04,
            "lidar_azimuth_steps >= 90": self.lidar_azimuth_steps >= 90,
            "street_step_m > 0": self.street_step_m > 0,
        }
        failed = [name for name, ok in checks.items() if not ok]
        if failed:
            raise ConfigError("invalid synth config: " + "; ".join(failed))


def synth_config_from(mapping: Mapping[str, Any] | None, where: str = "synth config") -> SynthConfig:
    """A SynthConfig from a mapping of field overrides (unknown key or wrong type -> ConfigError)."""
    return from_mapping(SynthConfig, mapping, where)


def synth_config_from_file(path: str | Path) -> SynthConfig:
    """A SynthConfig from a TOML file holding field overrides at top level."""
    return synth_config_from(load_toml(path), str(path))


__all__ = ["SynthConfig", "ConfigError", "synth_config_from", "synth_config_from_file"]
