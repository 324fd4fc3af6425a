"""Sensors that observe the ground-truth grid: the 2D lidar."""

from senseexpo_gym.sensors.lidar import Lidar, LidarConfig, LidarScan, beam_offsets_rad

__all__ = ["Lidar", "LidarConfig", "LidarScan", "beam_offsets_rad"]
