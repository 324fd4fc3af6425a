"""The one configuration object of the exploration environment, its defaults and named presets.

Every knob has one documented default here (HighwayEnv's ``default_config`` habit);
presets such as ``"mapex"`` are configurations, not code paths. Build one with
:func:`make_config` from a preset name plus (possibly nested) overrides::

    make_config("mapex", max_steps=500, lidar={"num_beams": 720})
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from senseexpo_gym.core.completion import MIN_FRONTIER_REGION_CELLS
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.robot.body import RobotConfig
from senseexpo_gym.sensors.lidar import LidarConfig

MAP_SOURCES = ("procedural", "collection", "file")
MAP_PICKS = ("fixed", "random", "per-seed")
START_MODES = ("published", "random")


@dataclass(frozen=True)
class ExplorationConfig:
    """Everything that defines an exploration episode (units in the field names).

    Map:
        map_source: ``"procedural"`` (generated floor plans, the embedded default),
            ``"collection"`` (a named real-map collection under the data root) or ``"file"``.
        map_collection: collection name for ``"collection"``: ``"kth"``, ``"kth-xml"``,
            ``"houseexpo"``, ``"houseexpo-json"``, ``"mrpb"``.
        map_path: a map file or folder for ``"file"``.
        map_pick: which map each reset uses: ``"fixed"`` (``map_index``), ``"random"``
            (drawn with the env's ``np_random``), ``"per-seed"`` (the reset seed picks it:
            map ``seed % count``; for procedural maps the seed is the generator's seed).
        map_index: the map used by ``"fixed"`` (for procedural maps: the generator seed).
        floorplan_preset: generator preset for procedural maps (``"flat"``, ``"house"``, ``"office"``).
        map_options: extra keyword arguments for the map loader (e.g. ``{"exterior": "unknown"}``
            for ROS maps whose outside is free but should not be explored).
        data_root: folder with the real maps (default: ``$SENSEEXPO_DATA`` or ``../shared/maps``).
        resolution_m: metres per cell of the simulation grid.
    Start:
        start_mode: ``"published"`` (the map's published start poses when it has any, drawn
            with ``np_random``) or ``"random"`` (a random free pose).
        start_clearance_m: free space around a random start pose.
    Sensor / robot / motion:
        lidar: :class:`LidarConfig`; robot: :class:`RobotConfig` (radius, step length).
        unknown_cost: extra A* cost per unknown cell (0 = unknown is as cheap as free).
        goal_tolerance_m: distance at which a commanded goal counts as reached.
        goal_timeout_steps: a goal commanded this many steps in a row is given up.
        give_up_radius_m: a goal given up (reached, unreachable or timed out) gives up the cells
            within this distance (metres): frontier cells left there are ones the lidar could not
            clear from there (:mod:`senseexpo_gym.core.completion`).
    Episode:
        max_steps: time steps before ``truncated``.
        coverage_target: ``terminated`` once observed coverage reaches it (1.0 = only when
            exploration is complete).
        min_frontier_region_cells: the smallest frontier region that is work left (cells);
            exploration is complete when no region this large has a reachable goal cell that is
            not given up (:func:`senseexpo_gym.core.completion.exploration_complete`).
        frontier_check_every_steps: how often that check runs besides after every goal reached
            or given up (the incremental frontier count runs every step).
    Prediction / observation:
        window_cells: side of the square local window fed to the predictor (cells).
        overview_cells: side of the fixed-size global overview image (cells of the image).
        predictor: registered predictor name (``"senseexpo-s-bce"``, the shipped SenseExpoNet-S fine-tuned with a
            BCE term, the default: chosen as the one the SenseExpo planner explored fastest with on training
            floors; regenerated, it is faster to 80 % but slower to 90 % than ``"senseexpo-s"`` there, see
            ``docs/results/real_floors/tuning_sensitivity.md``, section predictors; ``"senseexpo-s"``, ``"unet-s"``, ``"smoothing"``,
            ``"none"``, ...), a checkpoint
            path, or a :class:`~senseexpo_gym.predictors.base.Predictor` instance.
        predict_every_steps: run the predictor every this many steps (1 = every step), once a reader wants the
            predicted layer: the observation type (``belief_windows``), the policy (one whose ``reads_prediction``
            asks through ``PlannerView.request_prediction``), or the metrics (``predict_for_metrics``). With no
            reader the env makes no predictor call; a reader's first request predicts at once (a policy that
            reads from its first step sees exactly what an env predicting from the reset would give).
        predict_for_metrics: the map metrics (map coverage, map accuracy, correct map coverage, prediction
            accuracy, occupied IoU) read the prediction too, so every policy's are measured beside the env's
            predictor and tables compare across policies (default, as every ``docs/results`` table). False: only
            the observation and the policy ask; a policy that reads no prediction then costs no predictor call and
            its map metrics are those of its observed map alone (map coverage = observed coverage).
        global_prediction_refresh_steps: the shared whole-map prediction of the env's predictor
            (``PlannerView.global_prediction``, computed only when a policy asks) is recomputed
            when at least this many steps old.
        observation: the observation type, ``{"type": name, **options}``: ``"belief_windows"``
            (default) or ``"observed_windows"`` (:mod:`senseexpo_gym.envs.observation`).
    Action:
        action: the action type, ``{"type": name, **options}``: ``"goal_normalised"`` (default,
            a goal in [-1, 1]^2 over the map's extent) or ``"goal_cell"`` (the goal's (row, col))
            (:mod:`senseexpo_gym.envs.action`).
    Reward:
        reward_per_m2: reward per square metre of newly observed coverage region.
        step_cost: constant subtracted every step.
    """

    map_source: str = "procedural"
    map_collection: str | None = None
    map_path: str | None = None
    map_pick: str = "per-seed"
    map_index: int = 0
    floorplan_preset: str = "office"
    map_options: dict | None = None
    data_root: str | None = None
    resolution_m: float = 0.1

    start_mode: str = "published"
    start_clearance_m: float = 0.4

    lidar: LidarConfig = field(default_factory=LidarConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    unknown_cost: float = 2.0
    goal_tolerance_m: float = 0.3
    goal_timeout_steps: int = 400
    give_up_radius_m: float = 0.5

    max_steps: int = 1000
    coverage_target: float = 1.0
    min_frontier_region_cells: int = MIN_FRONTIER_REGION_CELLS
    frontier_check_every_steps: int = 25

    window_cells: int = 256
    overview_cells: int = 128
    predictor: Any = "senseexpo-s-bce"
    predict_every_steps: int = 5
    predict_for_metrics: bool = True
    global_prediction_refresh_steps: int = 10
    observation: dict = field(default_factory=lambda: {"type": "belief_windows"})

    action: dict = field(default_factory=lambda: {"type": "goal_normalised"})

    reward_per_m2: float = 1.0
    step_cost: float = 0.0

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ConfigError:
            return ConfigError(f"ExplorationConfig.{name} = {getattr(self, name)!r}: {why}")

        if self.map_source not in MAP_SOURCES:
            raise bad("map_source", f"must be one of {MAP_SOURCES}")
        if self.map_source == "collection" and not self.map_collection:
            raise bad("map_collection", "a collection name is required when map_source='collection'")
        if self.map_source == "file" and not self.map_path:
            raise bad("map_path", "a path is required when map_source='file'")
        if self.map_pick not in MAP_PICKS:
            raise bad("map_pick", f"must be one of {MAP_PICKS}")
        if self.map_index < 0:
            raise bad("map_index", "must be >= 0")
        if self.start_mode not in START_MODES:
            raise bad("start_mode", f"must be one of {START_MODES}")
        if not (math.isfinite(self.resolution_m) and 0.01 <= self.resolution_m <= 1.0):
            raise bad("resolution_m", "must be within [0.01, 1.0] metres per cell")
        if not self.start_clearance_m >= 0:
            raise bad("start_clearance_m", "must be >= 0")
        if not isinstance(self.lidar, LidarConfig):
            raise bad("lidar", "must be a LidarConfig (or a dict of its fields via make_config)")
        if not isinstance(self.robot, RobotConfig):
            raise bad("robot", "must be a RobotConfig (or a dict of its fields via make_config)")
        if not (math.isfinite(self.unknown_cost) and self.unknown_cost >= 0):
            raise bad("unknown_cost", "must be a finite number >= 0")
        if not self.goal_tolerance_m > 0:
            raise bad("goal_tolerance_m", "must be > 0")
        if not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise bad("max_steps", "must be an integer >= 1")
        for name in ("goal_timeout_steps", "min_frontier_region_cells", "global_prediction_refresh_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise bad(name, "must be an integer >= 1")
        if not (isinstance(self.give_up_radius_m, (int, float)) and math.isfinite(self.give_up_radius_m) and self.give_up_radius_m >= 0):
            raise bad("give_up_radius_m", "must be a finite number of metres >= 0")
        if not 0 < self.coverage_target <= 1:
            raise bad("coverage_target", "must be in (0, 1]")
        if not self.frontier_check_every_steps >= 1:
            raise bad("frontier_check_every_steps", "must be >= 1")
        if not (isinstance(self.window_cells, int) and 16 <= self.window_cells <= 1024 and self.window_cells % 16 == 0):
            raise bad("window_cells", "must be a multiple of 16 within [16, 1024] (a window larger than any sensible map is refused)")
        if not (isinstance(self.overview_cells, int) and 16 <= self.overview_cells <= 1024):
            raise bad("overview_cells", "must be an integer within [16, 1024]")
        if not (isinstance(self.predict_every_steps, int) and self.predict_every_steps >= 1):
            raise bad("predict_every_steps", "must be an integer >= 1")
        if not isinstance(self.predict_for_metrics, bool):
            raise bad("predict_for_metrics", "must be True or False")
        from senseexpo_gym.envs.action import make_action_type
        from senseexpo_gym.envs.observation import make_observation_type

        make_observation_type(self.observation, self.window_cells, self.overview_cells)  # a bad type or option fails here
        make_action_type(self.action)
        if not math.isfinite(self.reward_per_m2):
            raise bad("reward_per_m2", "must be finite")
        if not (math.isfinite(self.step_cost) and self.step_cost >= 0):
            raise bad("step_cost", "must be a finite number >= 0")

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (nested dicts) for logs and result files; a predictor instance becomes its name."""
        out = dataclasses.asdict(self)
        if not isinstance(self.predictor, str):
            out["predictor"] = getattr(self.predictor, "name", type(self.predictor).__name__)
        return out


#: Named presets: overrides of the defaults. ``"mapex"`` is MapEx's KTH setup
#: (10 cells per metre, 20 m range, 2500 beams over 360 degrees, 0.3 m per step, 1000 steps).
PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "mapex": {
        "resolution_m": 0.1,
        "lidar": {"num_beams": 2500, "fov_rad": 2 * math.pi, "max_range_m": 20.0},
        "robot": {"step_length_m": 0.3},
        "max_steps": 1000,
    },
}


def make_config(preset: str | ExplorationConfig | Mapping[str, Any] = "default", **overrides: Any) -> ExplorationConfig:
    """A config from a preset name (or a config, or a dict of fields over the default) plus overrides; nested
    ``lidar`` / ``robot`` take dicts."""
    if isinstance(preset, ExplorationConfig):
        base = preset
    elif isinstance(preset, Mapping):  # HighwayEnv style: gym.make(id, config={...})
        base = _apply(ExplorationConfig(), preset)
    elif isinstance(preset, str) and preset in PRESETS:
        base = _apply(ExplorationConfig(), PRESETS[preset])
    else:
        raise ConfigError(f"unknown config preset {preset!r}; known presets: {sorted(PRESETS)}")
    return _apply(base, overrides)


_NESTED = {"lidar": LidarConfig, "robot": RobotConfig}


def _apply(config: ExplorationConfig, overrides: Mapping[str, Any]) -> ExplorationConfig:
    known = {f.name for f in dataclasses.fields(ExplorationConfig)}
    changes: dict[str, Any] = {}
    for key, value in overrides.items():
        if key not in known:
            raise ConfigError(f"unknown ExplorationConfig field {key!r}; known fields: {sorted(known)}")
        if key in _NESTED and isinstance(value, Mapping):
            nested_type = _NESTED[key]
            nested_known = {f.name for f in dataclasses.fields(nested_type)}
            unknown = set(value) - nested_known
            if unknown:
                raise ConfigError(f"unknown {nested_type.__name__} field(s) {sorted(unknown)}; known fields: {sorted(nested_known)}")
            value = dataclasses.replace(getattr(config, key), **value)
        changes[key] = value
    return dataclasses.replace(config, **changes)
