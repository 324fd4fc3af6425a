"""A lidar sweep as data: :class:`BeamCast` (the beams to cast, filled in by a kernel) and :class:`LidarScan` (the result).

They live below both the sensor and the belief so that neither reaches into the other: the
lidar (``sensors/lidar.py``) draws noise and dropout and builds a :class:`BeamCast`; either the
cast runs on the ground truth alone (:meth:`BeamCast.cast`) or the belief casts it and marks
what the beams crossed in one fused pass (:meth:`senseexpo_gym.core.belief.BeliefMap.cast_and_integrate`),
writing only its own buffers. The kernels are those of :mod:`senseexpo_gym.core.raycast`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from senseexpo_gym.core import raycast
from senseexpo_gym.core.frame import GridFrame
from senseexpo_gym.core.grid import Pose


class LidarScan(NamedTuple):
    """One lidar scan (arrays of length ``num_beams``; treat them as read-only).

    Attributes:
        pose: the sensor pose the scan was taken from.
        angles_rad: float64 beam angles in the world frame, wrapped to [-pi, pi).
        ranges_m: float64 measured ranges: for a beam that hits, the distance to the boundary of the
            first blocking cell plus noise, clipped to [0, max_range_m]; exactly ``max_range_m`` for
            a beam that hits nothing within range and for a dropped beam.
        hits: bool, True where the beam hit a blocking cell (or the map edge) within range and was
            not dropped.
        dropped: bool, True where the beam returned nothing (dropout); such a beam reports no hit,
            ``max_range_m``, and adds nothing to a belief map.
        directions: (num_beams, 2) float64 unit direction ``(d_row, d_col)`` of each beam in cell
            coordinates (``(-sin, cos)`` of its angle); the belief update walks exactly these rays.
        end_cells_rc: (num_beams, 2) int64 ground-truth cell each noise-free ray ended in: the
            blocking cell it hit (possibly one cell off the map), else the cell it reached at max
            range. The belief update walks each beam to this cell, so range noise never opens a wall.
        max_range_m: the sensor's maximum range.
        frame: the :class:`GridFrame` of the grid scanned, checked by belief maps.
    """

    pose: Pose
    angles_rad: np.ndarray
    ranges_m: np.ndarray
    hits: np.ndarray
    dropped: np.ndarray
    directions: np.ndarray
    end_cells_rc: np.ndarray
    max_range_m: float
    frame: GridFrame

    @property
    def num_beams(self) -> int:
        return int(self.angles_rad.shape[0])

    def end_points_m(self) -> np.ndarray:
        """(num_beams, 2) world (x, y) of each beam's measured end point."""
        x = self.pose.x_m + self.ranges_m * np.cos(self.angles_rad)
        y = self.pose.y_m + self.ranges_m * np.sin(self.angles_rad)
        return np.stack([x, y], axis=1)


@dataclass(eq=False)
class BeamCast:
    """The beams of one sweep to cast on a grid's blocking mask: geometry in, each beam's noise-free result out.

    Attributes (inputs):
        frame: the frame of the grid the blocking mask comes from.
        blocking: (H + 2, W + 2) uint8 padded blocking mask (:func:`raycast.padded_blocking_mask`).
        pose: sensor pose; ``row0`` / ``col0``: its continuous cell coordinates.
        offsets_rad / offset_cos / offset_sin: beam angles relative to the heading, and their cos / sin.
        max_range_m: the sensor's range; dropped: bool per beam, True = cast nothing.
    Outputs (filled by :meth:`cast` or by the belief's fused update): ``angles_rad``,
    ``directions``, ``ranges_m`` (noise-free), ``hits``, ``end_cells_rc`` as in :class:`LidarScan`.
    """

    frame: GridFrame
    blocking: np.ndarray
    pose: Pose
    row0: float
    col0: float
    offsets_rad: np.ndarray
    offset_cos: np.ndarray
    offset_sin: np.ndarray
    max_range_m: float
    dropped: np.ndarray
    angles_rad: np.ndarray = field(init=False)
    directions: np.ndarray = field(init=False)
    ranges_m: np.ndarray = field(init=False)
    hits: np.ndarray = field(init=False)
    end_cells_rc: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        n = int(self.offsets_rad.shape[0])
        self.angles_rad = np.empty(n, dtype=np.float64)
        self.directions = np.empty((n, 2), dtype=np.float64)
        self.ranges_m = np.empty(n, dtype=np.float64)
        self.hits = np.empty(n, dtype=np.bool_)
        self.end_cells_rc = np.empty((n, 2), dtype=np.int64)

    @property
    def max_range_cells(self) -> float:
        return self.max_range_m / self.frame.resolution_m

    def geometry_arguments(self) -> tuple:
        """The kernels' leading arguments (blocking mask through dropped beams), in their order."""
        return (self.blocking, self.row0, self.col0, self.pose.heading_rad, self.offsets_rad, self.offset_cos,
                self.offset_sin, self.max_range_cells, self.frame.resolution_m, self.max_range_m, self.dropped)

    def output_arguments(self) -> tuple:
        """The kernels' trailing output buffers, in their order."""
        return (self.angles_rad, self.directions, self.ranges_m, self.hits, self.end_cells_rc)

    def cast(self) -> None:
        """Fill the outputs from the ground truth alone (no belief update)."""
        raycast.cast_beams(*self.geometry_arguments(), *self.output_arguments())
