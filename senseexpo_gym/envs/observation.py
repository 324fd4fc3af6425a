"""Observation types: what the env shows a learning agent, chosen by config (``observation={"type": ...}``).

Each type owns its (fixed-shape, Dict) space and its encoding from the env's state; images
are uint8 channel-first. Registered types:

* ``belief_windows`` (default):
    ``observed``  (3, S, S): the local window around the robot, channels free / uncertain /
                  obstacle (0 or 255), S = ``window_cells``.
    ``predicted`` (1, S, S): fused predicted occupancy of the same window, 0-255 = p(occupied).
    ``overview``  (3, G, G): the whole map shrunk to fit G = ``overview_cells`` (aspect kept,
                  padded as unknown): observed map (free 255, unknown 128, wall 0),
                  predicted occupancy, and the robot's position.
    ``pose``      (4,) float32: x, y normalised over the map's extent, cos and sin of the heading.
* ``observed_windows``: the same without ``predicted`` (an agent that must not see the
  prediction, e.g. the no-prediction baseline of a learned selector).

New types register with :func:`register_observation_type`; they read the env's state
through :class:`ObservationSource`, nothing else.
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import numpy as np
from gymnasium import spaces

from senseexpo_gym.core.belief import BeliefMap, encode_window_into
from senseexpo_gym.core.grid import OccupancyGrid, Pose
from senseexpo_gym.envs.overview import BlockOverview
from senseexpo_gym.errors import ConfigError


class ObservationSource(NamedTuple):
    """The state an observation type reads, handed over by the env each step: the map's frame, belief, pose, overview."""

    grid: OccupancyGrid
    belief: BeliefMap
    robot_pose: Pose
    overview: BlockOverview


class ObservationType:
    """Base of every observation type: the space and the encoding of the env's current state."""

    name = "base"

    def __init__(self, window_cells: int, overview_cells: int, **options: Any) -> None:
        if options:
            raise ConfigError(f"observation type {self.name!r} takes no option(s) {sorted(options)}")
        self.window_cells = window_cells
        self.overview_cells = overview_cells

    def space(self) -> spaces.Dict:
        raise NotImplementedError

    def observe(self, source: ObservationSource) -> dict[str, np.ndarray]:
        raise NotImplementedError


class BeliefWindows(ObservationType):
    """``belief_windows``: observed and predicted local windows, the overview and the pose (module docstring)."""

    name = "belief_windows"
    with_prediction = True

    def space(self) -> spaces.Dict:
        s, g = self.window_cells, self.overview_cells
        entries = {"observed": spaces.Box(0, 255, (3, s, s), np.uint8)}
        if self.with_prediction:
            entries["predicted"] = spaces.Box(0, 255, (1, s, s), np.uint8)
        entries["overview"] = spaces.Box(0, 255, (3, g, g), np.uint8)
        entries["pose"] = spaces.Box(-1.0, 1.0, (4,), np.float32)
        return spaces.Dict(entries)

    def observe(self, source: ObservationSource) -> dict[str, np.ndarray]:
        s = self.window_cells
        pose = source.robot_pose
        frame = source.grid.frame
        centre = frame.cell_of(pose.x_m, pose.y_m)
        out = {"observed": encode_window_into(source.belief.observed, centre, np.empty((3, s, s), np.uint8))}
        if self.with_prediction:
            out["predicted"] = source.belief.predicted_window_bytes(centre, np.empty((s, s), np.uint8))[None]
        out["overview"] = source.overview.image(frame.world_to_cell(pose.x_m, pose.y_m))
        x_norm, y_norm = frame.normalised_from_world(pose.x_m, pose.y_m)
        pose_values = (float(x_norm), float(y_norm), math.cos(pose.heading_rad), math.sin(pose.heading_rad))
        out["pose"] = np.array([min(max(v, -1.0), 1.0) for v in pose_values], np.float32)  # = clipping the float32 values
        return out


class ObservedWindows(BeliefWindows):
    """``observed_windows``: :class:`BeliefWindows` without the ``predicted`` window."""

    name = "observed_windows"
    with_prediction = False


OBSERVATION_TYPES: dict[str, Callable[..., ObservationType]] = {}


def register_observation_type(name: str, factory: Callable[..., ObservationType]) -> None:
    """Make ``observation={"type": name, **options}`` build ``factory(window_cells, overview_cells, **options)``."""
    if not isinstance(name, str) or not name:
        raise ConfigError(f"an observation type name must be a non-empty string, got {name!r}")
    OBSERVATION_TYPES[name] = factory


def make_observation_type(spec: dict[str, Any], window_cells: int, overview_cells: int) -> ObservationType:
    """The observation type of a config entry ``{"type": name, **options}``."""
    if not isinstance(spec, dict) or "type" not in spec:
        raise ConfigError(f"ExplorationConfig.observation must be a dict with a 'type' key, got {spec!r}")
    factory = OBSERVATION_TYPES.get(spec["type"])
    if factory is None:
        raise ConfigError(f"unknown observation type {spec['type']!r}; known types: {sorted(OBSERVATION_TYPES)}")
    options = {k: v for k, v in spec.items() if k != "type"}
    try:
        return factory(window_cells, overview_cells, **options)
    except TypeError as exc:
        raise ConfigError(f"observation type {spec['type']!r}: {exc}") from None


register_observation_type(BeliefWindows.name, BeliefWindows)
register_observation_type(ObservedWindows.name, ObservedWindows)
