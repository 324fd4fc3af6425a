"""The robot's body: a disk that moves in straight lines and never enters a wall of the ground truth.

Collisions are resolved with pymunk (Chipmunk2D). The ground truth becomes, once, a static
pymunk space holding one zero-thickness segment per maximal straight run of cell edges
between a blocked and an unblocked cell (every non-FREE cell blocks, and so does the
outside of the map). A move is a swept-circle query (``Space.segment_query`` with the
robot's radius plus a tiny skin) that stops at the first contact, then optionally slides
once along the wall it touched. Invariant: a pose returned by :class:`RobotBody` has a
clearance of at least ``radius_m`` to every blocked cell, and every straight piece of the
motion keeps that clearance all along.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

from senseexpo_gym.core.grid import FREE, OccupancyGrid, Pose
from senseexpo_gym.errors import ActionError, ConfigError, StartPoseError

SKIN_M = 1e-6
"""Extra radius used in the sweeps, so that a robot stopped at a contact keeps a clearance of ``radius_m + SKIN_M``."""

BLOCKED_PROGRESS_FRACTION = 0.25
"""A move that collides and brings the robot closer to its target by less than this fraction of the asked distance is *blocked*."""

_SLIDE_OUTWARD = 1e-6  # outward tilt of a slide direction, so that it moves (very slightly) away from the wall touched


@dataclass(frozen=True)
class RobotConfig:
    """The robot's size and per-step travel (defaults as in MapEx's KTH setup)."""

    radius_m: float = 0.2
    step_length_m: float = 0.3

    def __post_init__(self) -> None:
        for name in ("radius_m", "step_length_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"RobotConfig.{name} must be a positive finite number of metres, got {value!r}")
            object.__setattr__(self, name, float(value))


@dataclass(frozen=True, eq=False)
class MoveResult:
    """Outcome of one :meth:`RobotBody.move_toward` call.

    Attributes:
        pose: the pose after the move; heading = direction of the last piece of motion
            (or of the target when the robot could not move at all).
        distance_m: length of the path travelled (straight pieces summed).
        collided: a wall stopped the straight motion before it covered the asked distance.
        blocked: it collided and got closer to the target by less than
            ``BLOCKED_PROGRESS_FRACTION`` of the asked distance.
        trace_xy_m: (n, 2) world points of the polyline travelled: start, contact point if
            the robot slid, end. Every straight piece keeps the full clearance.
    """

    pose: Pose
    distance_m: float
    collided: bool
    blocked: bool
    trace_xy_m: np.ndarray


def wall_segments_m(grid: OccupancyGrid) -> np.ndarray:
    """(N, 4) world segments ``x0, y0, x1, y1`` along every maximal straight run of cell edges between blocked and unblocked cells.

    Every non-FREE cell blocks and the outside of the map blocks, so the map's own border
    is a wall wherever a border cell is free. A disk whose centre lies in free space
    overlaps a blocked cell exactly when it overlaps one of these segments.
    """
    blocked = np.pad(grid.cells != FREE, 1, constant_values=True)
    horizontal = blocked[1:, 1:-1] != blocked[:-1, 1:-1]  # (H + 1, W): edge on row boundary i, column c
    vertical = blocked[1:-1, 1:] != blocked[1:-1, :-1]  # (H, W + 1): edge on column boundary c, row r
    h_line, h_start, h_stop = _runs_along_rows(horizontal)
    v_line, v_start, v_stop = _runs_along_rows(vertical.T)
    height = grid.shape[0]
    res = grid.resolution_m
    x0, y0 = grid.origin_m
    h_y = y0 + (height - h_line) * res
    v_x = x0 + v_line * res
    horizontal_m = np.stack([x0 + h_start * res, h_y, x0 + h_stop * res, h_y], axis=1)
    vertical_m = np.stack([v_x, y0 + (height - v_start) * res, v_x, y0 + (height - v_stop) * res], axis=1)
    return np.concatenate([horizontal_m, vertical_m]).astype(float)


def _runs_along_rows(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(line, start, stop) of every maximal run of True along axis 1 of a 2-D bool mask; stop is exclusive."""
    padded = np.zeros((mask.shape[0], mask.shape[1] + 2), dtype=np.int8)
    padded[:, 1:-1] = mask
    step = np.diff(padded, axis=1)
    line, start = np.nonzero(step == 1)
    _, stop = np.nonzero(step == -1)
    return line, start, stop


class RobotBody:
    """The robot as a pymunk disk in a static world built once from the ground-truth grid."""

    def __init__(self, grid: OccupancyGrid, config: RobotConfig = RobotConfig(), slide: bool = True) -> None:
        if not isinstance(grid, OccupancyGrid):
            raise ConfigError(f"RobotBody needs an OccupancyGrid, got {type(grid).__name__}")
        if not isinstance(config, RobotConfig):
            raise ConfigError(f"RobotBody config must be a RobotConfig, got {type(config).__name__}")
        self.grid = grid
        self.config = config
        self.slide = bool(slide)
        self._radius_m = config.radius_m
        self._query_radius_m = config.radius_m + SKIN_M
        self._filter = pymunk.ShapeFilter()
        self.space = pymunk.Space()
        static = self.space.static_body
        segments = wall_segments_m(grid)
        self.space.add(*[pymunk.Segment(static, (x0, y0), (x1, y1), 0.0) for x0, y0, x1, y1 in segments.tolist()])
        self.shape_count = len(segments)
        self.safety_reverts = 0  # moves undone by the final clearance check (expected to stay 0)
        self._set_state(0.0, 0.0, 0.0)
        self._placed = False

    # ------------------------------------------------------------------ state
    @property
    def pose(self) -> Pose:
        """The current pose (world metres, radians)."""
        self._require_placed()
        return self._pose

    def _set_state(self, x_m: float, y_m: float, heading_rad: float) -> None:
        """The one place position and heading change, so the Pose read ~9 times a step is built once."""
        self._pose = Pose(float(x_m), float(y_m), float(heading_rad))

    def clearance_m(self, x_m: float, y_m: float, max_distance_m: float = 1.0) -> float:
        """Distance from a world point to the nearest wall, capped at ``max_distance_m`` (negative never: walls are segments)."""
        info = self.space.point_query_nearest((float(x_m), float(y_m)), float(max_distance_m), self._filter)
        return max_distance_m if info is None else float(info.distance)

    def reset(self, pose: Pose | tuple[float, ...]) -> Pose:
        """Place the robot; raises :class:`StartPoseError` when the disk would leave the map or overlap a wall."""
        pose = self.grid.validate_pose(pose)
        clearance = self.clearance_m(pose.x_m, pose.y_m, self._radius_m)
        if clearance < self._radius_m:
            raise StartPoseError(
                f"map {self.grid.name!r}: start pose ({pose.x_m:.3f} m, {pose.y_m:.3f} m) has {clearance:.3f} m "
                f"clearance to the nearest wall, the robot's radius is {self._radius_m:.3f} m"
            )
        self._set_state(pose.x_m, pose.y_m, pose.heading_rad)
        self._placed = True
        return self.pose

    # ------------------------------------------------------------------ motion
    def move_toward(self, target_xy_m: tuple[float, float] | np.ndarray, max_distance_m: float) -> MoveResult:
        """Drive straight toward a world point for at most ``max_distance_m``, stopping (and sliding) at walls.

        Written in scalar arithmetic (a move is two coordinates: numpy's per-call overhead cost more than
        the arithmetic); the slide after a contact, which is rare, works on small arrays.
        """
        self._require_placed()
        target_x, target_y = _finite_point(target_xy_m)
        if not (math.isfinite(max_distance_m) and max_distance_m >= 0):
            raise ActionError(f"max_distance_m must be a finite number >= 0, got {max_distance_m!r}")
        start_x, start_y = self._pose.x_m, self._pose.y_m
        offset_x, offset_y = target_x - start_x, target_y - start_y
        distance_to_target = math.hypot(offset_x, offset_y)
        asked = min(distance_to_target, float(max_distance_m))
        if asked <= 0.0:
            return MoveResult(self.pose, 0.0, False, False, np.array([[start_x, start_y]]))
        direction_x, direction_y = offset_x / distance_to_target, offset_y / distance_to_target
        exact_end = (target_x, target_y) if asked == distance_to_target else None
        end_x, end_y, contact = self._sweep(start_x, start_y, direction_x, direction_y, asked, exact_end)
        collided = contact is not None
        trace = [(start_x, start_y), (end_x, end_y)]
        if contact is not None and self.slide:
            start, end, direction = np.array(trace[0]), np.array(trace[1]), np.array([direction_x, direction_y])
            trace.extend(tuple(point) for point in self._slide(end, direction, asked - _length(end - start), contact))
        end_x, end_y = trace[-1]
        if len(trace) > 2 and not self._is_clear(end_x, end_y):
            # Defensive: a slide that somehow ended too close to a wall is dropped (never observed).
            self.safety_reverts += 1
            trace = trace[:2]
            end_x, end_y = trace[-1]
        if not self._is_clear(end_x, end_y):
            # Defensive: the sweep's end failed the final clearance check; stay put, as if blocked.
            self.safety_reverts += 1
            trace, collided = [(start_x, start_y)], True
            end_x, end_y = start_x, start_y
        distance_m = 0.0
        heading_x, heading_y = direction_x, direction_y  # the target's direction when the robot did not move
        for (x0, y0), (x1, y1) in zip(trace, trace[1:]):
            piece_m = float(np.hypot(x1 - x0, y1 - y0))  # numpy's hypot, as the recorded distances always were
            distance_m += piece_m
            if piece_m > 0:
                heading_x, heading_y = x1 - x0, y1 - y0
        self._set_state(end_x, end_y, math.atan2(heading_y, heading_x))
        progress = distance_to_target - math.hypot(target_x - end_x, target_y - end_y)
        blocked = collided and progress < BLOCKED_PROGRESS_FRACTION * asked
        return MoveResult(self.pose, distance_m, collided, blocked, np.array(trace, dtype=float))

    def _sweep(
        self, x_m: float, y_m: float, direction_x: float, direction_y: float, length_m: float,
        exact_end: tuple[float, float] | None = None,
    ) -> tuple[float, float, pymunk.Shape | None]:
        """Sweep the disk from (x_m, y_m) along the direction for ``length_m`` (to ``exact_end`` when given);
        return the last safe point and the wall touched (None if free)."""
        end_x, end_y = (x_m + direction_x * length_m, y_m + direction_y * length_m) if exact_end is None else exact_end
        first_alpha = 1.0
        contact = None
        start = (float(x_m), float(y_m))
        for hit in self.space.segment_query(start, (float(end_x), float(end_y)), self._query_radius_m, self._filter):
            if hit.alpha > 0.0:
                if hit.alpha < first_alpha:
                    first_alpha, contact = hit.alpha, hit.shape
                continue
            # Already within the skin of this wall: a segment is convex, so the distance to it
            # along a straight line never decreases once it does not decrease at the start.
            gradient = hit.shape.point_query(start).gradient
            if direction_x * gradient.x + direction_y * gradient.y < 0.0:
                first_alpha, contact = 0.0, hit.shape
        if contact is None:
            return float(end_x), float(end_y), None
        along_m = length_m * first_alpha
        return float(x_m + direction_x * along_m), float(y_m + direction_y * along_m), contact

    def _slide(self, at: np.ndarray, direction: np.ndarray, remaining_m: float, wall: pymunk.Shape) -> list[np.ndarray]:
        """Use what is left of the move to slide along the wall touched; returns the extra trace points (maybe none)."""
        if remaining_m <= 1e-9:
            return []
        normal = wall.point_query((float(at[0]), float(at[1]))).gradient
        normal = np.array([normal.x, normal.y])
        into = float(direction @ normal)
        if into >= 0.0:
            return []
        tangent = (direction - into * normal) * remaining_m
        slide_m = _length(tangent)
        if slide_m <= 1e-9:
            return []
        slide_direction = tangent / slide_m + _SLIDE_OUTWARD * normal
        slide_direction /= _length(slide_direction)
        end_x, end_y, _ = self._sweep(at[0], at[1], slide_direction[0], slide_direction[1], slide_m)
        end = np.array([end_x, end_y])
        return [end] if _length(end - at) > 0 else []

    def _is_clear(self, x_m: float, y_m: float) -> bool:
        return self.clearance_m(x_m, y_m, self._radius_m) >= self._radius_m

    def _require_placed(self) -> None:
        if not self._placed:
            raise StartPoseError(f"map {self.grid.name!r}: the robot has no pose yet; call RobotBody.reset(pose) first")


def _length(v: np.ndarray) -> float:
    return float(math.hypot(v[0], v[1]))


def _finite_point(value: object) -> tuple[float, float]:
    """(x, y) floats of a move target (a pair, or any array of two numbers); ActionError for anything else."""
    try:
        flat = value.reshape(-1) if isinstance(value, np.ndarray) else value
        if len(flat) == 2:  # type: ignore[arg-type]
            x, y = float(flat[0]), float(flat[1])  # type: ignore[index]
            if math.isfinite(x) and math.isfinite(y):
                return x, y
    except (TypeError, ValueError):
        pass
    raise ActionError(f"move target must be two finite world coordinates (x_m, y_m), got {value!r}")
