"""A simulated 2D lidar on a ground-truth occupancy grid: exact grid ray casting, optional range noise and dropout.

Every non-FREE ground-truth cell (occupied or unknown) blocks beams, and so does everything
off the map. The traversal is the exact 4-connected one of :mod:`senseexpo_gym.core.raycast`,
so no beam passes through a one-cell-thick wall, diagonal walls included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from senseexpo_gym.core import raycast
from senseexpo_gym.core.grid import OccupancyGrid, Pose
from senseexpo_gym.core.scan import BeamCast, LidarScan
from senseexpo_gym.errors import ConfigError

if TYPE_CHECKING:
    from senseexpo_gym.core.belief import BeliefMap, BeliefUpdate

__all__ = ["Lidar", "LidarConfig", "LidarScan", "beam_offsets_rad"]

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class LidarConfig:
    """Lidar parameters (defaults: a 720-beam, 360-degree, 20 m noise-free scanner).

    Attributes:
        num_beams: number of beams per scan, >= 1.
        fov_rad: angular field of view in radians, in (0, 2*pi]. A full circle spaces the beams
            ``2*pi / num_beams`` apart with beam ``num_beams // 2`` straight ahead (so for an even
            count the first beam points straight back, as in a ROS LaserScan from -pi); a partial
            field of view spreads them evenly over ``[heading - fov/2, heading + fov/2]``, both
            ends included. A single beam points straight ahead.
        max_range_m: maximum range in metres, > 0.
        range_noise_std_m: standard deviation in metres of the zero-mean Gaussian noise added to
            the range of every beam that hits (then clipped to ``[0, max_range_m]``), >= 0.
        dropout_prob: probability in [0, 1) that a beam returns nothing (see :class:`LidarScan`).
    """

    num_beams: int = 720
    fov_rad: float = _TWO_PI
    max_range_m: float = 20.0
    range_noise_std_m: float = 0.0
    dropout_prob: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.num_beams, bool) or not isinstance(self.num_beams, (int, np.integer)) or self.num_beams < 1:
            raise ConfigError(f"LidarConfig.num_beams must be an integer >= 1, got {self.num_beams!r}")
        object.__setattr__(self, "num_beams", int(self.num_beams))
        _check_real("fov_rad", self.fov_rad, 0.0, _TWO_PI + 1e-9, low_open=True, bounds="in (0, 2*pi]")
        _check_real("max_range_m", self.max_range_m, 0.0, math.inf, low_open=True, bounds="> 0")
        _check_real("range_noise_std_m", self.range_noise_std_m, 0.0, math.inf, bounds=">= 0")
        _check_real("dropout_prob", self.dropout_prob, 0.0, 1.0, high_open=True, bounds="in [0, 1)")
        object.__setattr__(self, "fov_rad", min(float(self.fov_rad), _TWO_PI))
        for name in ("max_range_m", "range_noise_std_m", "dropout_prob"):
            object.__setattr__(self, name, float(getattr(self, name)))


def _check_real(name: str, value: object, low: float, high: float, *, low_open: bool = False,
                high_open: bool = False, bounds: str) -> None:
    """Raise ConfigError naming ``LidarConfig.<name>`` unless ``value`` is a finite real within bounds."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if ok:
        v = float(value)
        ok = math.isfinite(v) and (v > low if low_open else v >= low) and (v < high if high_open else v <= high)
    if not ok:
        raise ConfigError(f"LidarConfig.{name} must be a finite number {bounds}, got {value!r}")


def beam_offsets_rad(config: LidarConfig) -> np.ndarray:
    """Beam angles relative to the heading, as documented on :class:`LidarConfig`."""
    n = config.num_beams
    if config.fov_rad >= _TWO_PI:
        return (np.arange(n, dtype=np.float64) - n // 2) * (_TWO_PI / n)
    if n == 1:
        return np.zeros(1, dtype=np.float64)
    return np.linspace(-config.fov_rad / 2.0, config.fov_rad / 2.0, n, dtype=np.float64)


class Lidar:
    """A 2D lidar on one ground-truth grid; :meth:`scan` is deterministic given the rng passed in."""

    def __init__(self, config: LidarConfig, grid: OccupancyGrid) -> None:
        if not isinstance(config, LidarConfig):
            raise ConfigError(f"Lidar config must be a LidarConfig, got {type(config).__name__}")
        if not isinstance(grid, OccupancyGrid):
            raise ConfigError(f"Lidar grid must be an OccupancyGrid, got {type(grid).__name__}")
        self.config = config
        self.grid = grid
        self.frame = grid.frame
        self._blocking = raycast.padded_blocking_mask(grid.cells)
        self._offsets_rad = beam_offsets_rad(config)
        self._offset_cos = np.cos(self._offsets_rad)
        self._offset_sin = np.sin(self._offsets_rad)

    def scan(self, pose: Pose | Sequence[float], rng: np.random.Generator) -> LidarScan:
        """Scan from ``pose`` (world metres, radians); noise and dropout draw from ``rng`` only."""
        cast, noise = self._prepare(pose, rng)
        cast.cast()
        return self._finish(cast, noise)

    def scan_into(self, belief: "BeliefMap", pose: Pose | Sequence[float],
                  rng: np.random.Generator) -> tuple[LidarScan, "BeliefUpdate"]:
        """Scan and integrate the scan into ``belief`` in one fused pass (:meth:`BeliefMap.cast_and_integrate`): the
        same scan and the same update as ``belief.integrate_scan(pose, lidar.scan(pose, rng))``, about twice as fast."""
        if belief.frame != self.frame:
            raise ConfigError(f"belief map frame {belief.frame} differs from the lidar's grid frame {self.frame}")
        cast, noise = self._prepare(pose, rng)
        update = belief.cast_and_integrate(cast)
        return self._finish(cast, noise), update

    # ------------------------------------------------------------------ internals
    def _prepare(self, pose: Pose | Sequence[float], rng: np.random.Generator) -> tuple[BeamCast, np.ndarray | None]:
        """Validate inputs, draw noise then dropout (fixed order), and build the sweep to cast."""
        try:
            pose = Pose(*map(float, pose))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"lidar pose must be (x_m, y_m, heading_rad) numbers, got {pose!r}") from exc
        if not (math.isfinite(pose.x_m) and math.isfinite(pose.y_m) and math.isfinite(pose.heading_rad)):
            raise ConfigError(f"lidar pose must be finite, got {pose!r}")
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"lidar rng must be a numpy.random.Generator, got {type(rng).__name__}")
        row0, col0 = self.frame.world_to_cell(pose.x_m, pose.y_m)
        n = self.config.num_beams
        noise = rng.normal(0.0, self.config.range_noise_std_m, n) if self.config.range_noise_std_m > 0 else None
        if self.config.dropout_prob > 0:
            dropped = rng.random(n) < self.config.dropout_prob
        else:
            dropped = np.zeros(n, dtype=np.bool_)
        cast = BeamCast(self.frame, self._blocking, pose, row0, col0, self._offsets_rad, self._offset_cos, self._offset_sin,
                        self.config.max_range_m, dropped)
        return cast, noise

    def _finish(self, cast: BeamCast, noise: np.ndarray | None) -> LidarScan:
        """Add range noise to the beams that hit, then package the scan."""
        ranges_m = cast.ranges_m
        if noise is not None:
            noisy = np.clip(ranges_m + noise, 0.0, self.config.max_range_m)
            np.copyto(ranges_m, noisy, where=cast.hits)
        return LidarScan(cast.pose, cast.angles_rad, ranges_m, cast.hits, cast.dropped, cast.directions, cast.end_cells_rc,
                         self.config.max_range_m, self.frame)
