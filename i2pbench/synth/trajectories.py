"""Smooth camera and vehicle paths, evaluated at any (fractional) frame number `s`.

Being continuous in `s` lets TUM's 100 Hz ground truth sample the same path as the images, from
before the first image to after the last. Poses are camera-to-world, camera axes x right, y down,
z forward (the optical frame), world z up.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import make_pose
from .config import SynthConfig


class Jitter:
    """Band-limited shake: per channel a sum of three sinusoids with random periods of 4-25 frames."""

    def __init__(self, rng: np.random.Generator, channels: int):
        self.freq = 1.0 / rng.uniform(4.0, 25.0, size=(3, channels))
        self.phase = rng.uniform(0, 2 * np.pi, size=(3, channels))

    def __call__(self, s: float) -> np.ndarray:
        """Values in about [-1, 1] per channel at frame `s`."""
        return np.sin(2 * np.pi * self.freq * s + self.phase).sum(axis=0) / np.sqrt(3)


def look_rotation(forward: np.ndarray, roll_deg: float = 0.0) -> np.ndarray:
    """Camera-to-world rotation of an optical frame looking along `forward` with world z up."""
    z = forward / np.linalg.norm(forward)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    return R @ Rotation.from_euler("z", roll_deg, degrees=True).as_matrix()


class HandheldPath:
    """A person walking a slow loop around `centre`, sweeping the view left and right, looking
    slightly down, with a small hand shake. Each instance (seeded) has its own phase and heading."""

    def __init__(self, centre: np.ndarray, config: SynthConfig, rng: np.random.Generator):
        self.centre, self.config = np.asarray(centre, float), config
        self.loop_phase = rng.uniform(0, 2 * np.pi)
        self.loop_direction = 1 if rng.uniform() < 0.5 else -1
        self.heading = rng.uniform(0, 2 * np.pi)
        self.look_phase = rng.uniform(0, 2 * np.pi)
        self.jitter = Jitter(rng, 6)

    def pose(self, s: float) -> np.ndarray:
        """4x4 camera-to-world at frame `s`."""
        c = self.config
        shake = self.jitter(s)
        a = self.loop_phase + self.loop_direction * 2 * np.pi * s / c.path_period_frames
        position = self.centre + np.array([c.path_radius_m * np.cos(a), c.path_radius_m * np.sin(a), 0.06 * np.sin(a * 2)])
        position = position + c.jitter_m * shake[:3]
        yaw = self.heading + np.radians(c.look_amplitude_deg) * np.sin(2 * np.pi * s / c.look_period_frames + self.look_phase)
        pitch = np.radians(c.pitch_deg + 6.0 * np.sin(2 * np.pi * s / (0.7 * c.look_period_frames)))
        yaw, pitch = yaw + np.radians(c.jitter_deg) * shake[3], pitch + np.radians(c.jitter_deg) * shake[4]
        forward = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
        return make_pose(look_rotation(forward, c.jitter_deg * shake[5]), position)


class DrivingPath:
    """A vehicle driving along +x at `street_step_m` per frame in its lane, swaying gently, with small
    pitch/roll from the suspension. Poses are of the vehicle frame (x forward, y left, z up) at the
    LiDAR's height."""

    def __init__(self, config: SynthConfig, rng: np.random.Generator):
        self.config = config
        self.sway_period = rng.uniform(40, 80)
        self.sway_phase = rng.uniform(0, 2 * np.pi)
        self.jitter = Jitter(rng, 2)

    def pose(self, s: float) -> np.ndarray:
        """4x4 vehicle-to-world at frame `s`."""
        c = self.config
        w = 2 * np.pi / self.sway_period
        x = c.street_step_m * s
        y = c.lane_offset_m + c.lane_sway_m * np.sin(w * s + self.sway_phase)
        heading = np.arctan2(c.lane_sway_m * w * np.cos(w * s + self.sway_phase), c.street_step_m)
        pitch, roll = 0.3 * self.jitter(s)
        R = Rotation.from_euler("ZYX", [heading, np.radians(pitch), np.radians(roll)]).as_matrix()
        return make_pose(R, [x, y, c.lidar_height_m])
