"""Soak test: thousands of short random episodes over every env id, map collection, policy and config range.

    python benchmarks/soak.py --episodes 10000 [--seed 0] [--workers 2] [--out runs/soak]
    python benchmarks/soak.py --episodes 200 --seed 0 --no-progress      # the CI slice
    python benchmarks/soak.py --start-index 1234 --episodes 1 --out /tmp/one   # replay one episode

Episode ``i`` is a pure function of ``(--seed, i)`` (:func:`draw_episode`, drawn with
``np.random.default_rng([seed, i])``), so a resumed run, a slice (``--start-index``) or a
replay draws exactly the same episodes. The draw is stratified: env id ``i % 6``, map kind
``(i + i // 30) % 10`` (the env id's own map, the procedural presets flat / house / office, the
collections kth, kth-xml, houseexpo, houseexpo-json, mrpb, mrpb-5cm), policy ``(i + i // 12) % 4``,
so any 30 consecutive episodes cover every env id, map kind and policy. The rest is random
within the documented ranges (each numeric field at one of its ends 1 in 10 times): lidar beams (90..2500), field of view, range (2..20 m), range
noise (0..0.05 m), dropout (0..0.2), robot radius (0.1..0.3 m) and step length (0.1..0.5 m),
window (multiples of 16 in 64..256) and overview (32..256) sizes, predictor (none / smoothing,
the shipped ``senseexpo-s`` in 1 of 10), predict period, start mode, resolution (0.05 m on small
maps), the env's own max_steps and coverage target (sometimes small, so truncation and
termination happen), MRPB exterior handling, MapEx variant; in 1 of 7 episodes the env id's
registered configuration is kept as is (only predictor and map chosen). Each episode runs
``policy.act`` -> ``env.step`` until the policy is done, the env terminates or truncates, or
a step budget drawn in ``[10, --max-steps]`` (halved on the large KTH floors) runs out.

Checked at reset and after every step (public API only: ``env.unwrapped.grid`` and
``env.unwrapped.planner_view()``):

* no exception from make, reset, ``policy.act`` or ``env.step``;
* ``wall_overlap`` / ``outside_map``: the robot disk of radius ``robot_radius_m - 1e-6`` intersects
  no non-FREE ground-truth cell square and lies inside the map (the body's clearance invariant);
* ``wall_observed_free``: no ground-truth OCCUPIED cell is observed FREE;
* ``belief_mismatch``: no other observed cell contradicts the ground truth (observed FREE on a
  ground-truth UNKNOWN cell, observed OCCUPIED on a FREE one: beams stop at every non-FREE cell);
* ``metric_range``: every metric of ``senseexpo_gym.metrics.METRIC_NAMES`` in info is in [0, 1];
  ``coverage_decreased``: observed coverage never shrinks;
* ``observation_space``: ``observation_space.contains(observation)``;
* at reset and at the end, ``metric_recount``: every metric equals
  :func:`senseexpo_gym.metrics.reference_metrics` (the whole-map recount) to 1e-9, and
  ``predicted_map``: the predicted map is finite, in [0, 1], and 0 / 1 on observed free / occupied cells.

Reproducibility: the env and the policy are reset with the episode's seed (MapEx's Monte-Carlo
dropout masks come from that seed too), so a rerun gives the same record.

Every exception is a failure (status ``failed``, kind ``exception:<phase>``), except the ones the
draw provokes on purpose, listed in :data:`PROVOKED_ERRORS`: each names the exception class, a
pattern of its message, the phase (``reset``) and the drawn field that provokes it, and holds only
when the episode drew that field (e.g. a ``StartPoseError`` for a published start too narrow for
the robot counts only when the episode drew a robot wider than its env id's; a ``MapFormatError`` only
for a drawn file of :data:`REFUSED_MAP_FILES`, the KTH XML floor whose scale is -1). Such an episode is
recorded as ``provoked`` with the entry's name and the message; a missing or unreadable map file,
a predictor that fails to load or any other library error is a failure like a crash. ``main``
prints every failure: its kind, exception type and message, and the case (env id, map, policy,
seed, the drawn config) with the command that replays it.

Output: ``--out DIR/episodes.jsonl``, one JSON line per episode (index, seeds, env id, map,
policy, the drawn config, steps, termination, final metrics, wall_s, status ok / provoked /
failed, the provoked entry, failure kind, step and message), each appended with a single ``write`` + fsync. A rerun
with the same ``--out`` drops a truncated last line and runs only the missing indices (lines
may be out of index order with ``--workers`` > 1); a stored record with a status this version
does not know (``skipped``, from before :data:`PROVOKED_ERRORS`) is run again. The summary covers every episode of the
requested range in the file; the exit status is 1 when any of them failed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import sys
import time
import traceback
from collections import Counter
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

EPISODES_FILE = "episodes.jsonl"
METRIC_TOLERANCE = 1e-9
DISK_TOLERANCE_M = 1e-6  # the body keeps radius_m + 1e-6 (its sweep skin); test the disk of radius_m - 1e-6
MIN_STEP_BUDGET = 10
DEFAULT_MAX_STEPS = 60
LARGE_MAP_KINDS = ("kth",)  # the KTH floors (up to 442 x 1327 cells at 0.1 m): half the step budget
SHIPPED_PREDICTOR = "senseexpo-s"
PROCEDURAL_PRESETS = ("flat", "house", "office")
SMALL_MAP_KINDS = ("procedural:flat", "procedural:house", "houseexpo", "houseexpo-json", "mrpb-5cm")  # may run at 0.05 m
STATUSES = ("ok", "provoked", "failed")


# ---------------------------------------------------------------------- what is drawn
def env_ids() -> tuple[str, ...]:
    from senseexpo_gym.envs.registration import ENV_SPECS

    return tuple(ENV_SPECS)


def map_kinds() -> tuple[str, ...]:
    """``native`` (the env id's own map), ``procedural:<preset>`` and every collection name."""
    from senseexpo_gym.loaders.collections import COLLECTIONS

    return ("native", *(f"procedural:{p}" for p in PROCEDURAL_PRESETS), *COLLECTIONS)


def policy_names() -> tuple[str, ...]:
    from senseexpo_gym.policies import POLICY_NAMES

    return tuple(POLICY_NAMES)


@lru_cache(maxsize=None)
def _collection_paths(name: str) -> tuple[str, ...]:
    """The collection's map paths relative to the data root (sorted, as the env indexes them)."""
    from senseexpo_gym.loaders.collections import data_root, list_collection

    root = data_root()
    return tuple(str(p.relative_to(root)) for p in list_collection(name))


def _native_map(env_id: str) -> tuple[str, str | None, str]:
    """(map_source, collection, procedural preset) of a registered env id's own map."""
    from senseexpo_gym.envs.config import ExplorationConfig
    from senseexpo_gym.envs.registration import ENV_SPECS

    spec = ENV_SPECS[env_id]
    return (spec.get("map_source", ExplorationConfig.map_source), spec.get("map_collection"),
            spec.get("floorplan_preset", ExplorationConfig.floorplan_preset))


def _r(x: float, digits: int = 4) -> float:
    return round(float(x), digits)


def _edge_or(rng: np.random.Generator, low: float, high: float, draw: Callable[[], float]) -> float:
    """An end of the documented range (1 in 20 each), else ``draw()``: the edges are where range bugs live."""
    u = rng.random()
    return low if u < 0.05 else high if u < 0.10 else draw()


def draw_episode(seed: int, index: int, max_steps: int = DEFAULT_MAX_STEPS) -> dict[str, Any]:
    """Episode ``index`` of the soak with seed ``seed``: env id, map, policy, config, seeds, step budget (plain data).

    A pure function of ``(seed, index, max_steps)`` and the data root's file lists; see the module docstring.
    """
    rng = np.random.default_rng([int(seed), int(index)])
    ids, kinds, policies = env_ids(), map_kinds(), policy_names()
    env_id = ids[index % len(ids)]
    kind = kinds[(index + index // 30) % len(kinds)]
    policy = policies[(index + index // 12) % len(policies)]

    overrides: dict[str, Any] = {}
    map_info: dict[str, Any] = {"kind": kind}
    if kind == "native":
        source, collection, preset = _native_map(env_id)
    elif kind.startswith("procedural:"):
        source, collection, preset = "procedural", None, kind.split(":", 1)[1]
    else:
        source, collection, preset = "collection", kind, None
    if source == "procedural":
        generator_seed = int(rng.integers(0, 2**31 - 1))
        overrides.update(map_source="procedural", floorplan_preset=preset, map_pick="fixed", map_index=generator_seed)
        map_info.update(source="procedural", preset=preset, index=generator_seed)
    else:
        paths = _collection_paths(collection)
        k = int(rng.integers(len(paths)))
        map_info.update(source="collection", collection=collection, index=k, path=paths[k])
        if kind != "native" and rng.random() < 0.2:  # the same map through map_source="file"
            from senseexpo_gym.loaders.collections import data_root

            map_info["source"] = "file"
            overrides.update(map_source="file", map_path=str(data_root() / paths[k]))
        else:
            overrides.update(map_source="collection", map_collection=collection, map_pick="fixed", map_index=k)
        if kind != "native":  # the env id's map_options belong to its own maps
            overrides["map_options"] = {"exterior": str(rng.choice(["keep", "unknown"]))} if collection.startswith("mrpb") else None
    map_info["large"] = (kind if kind != "native" else (collection or "")) in LARGE_MAP_KINDS

    predictor = str(rng.choice(["none", "smoothing", SHIPPED_PREDICTOR], p=[0.45, 0.45, 0.10]))
    registered = bool(rng.random() < 1 / 7)
    overrides["predictor"] = predictor
    if not registered:
        full_circle = rng.random() < 0.8
        overrides["lidar"] = {
            "num_beams": int(_edge_or(rng, 90, 2500, lambda: round(math.exp(rng.uniform(math.log(90), math.log(2500)))))),
            "fov_rad": _r(2 * math.pi if full_circle else rng.uniform(math.pi / 2, 2 * math.pi), 6),
            "max_range_m": _r(_edge_or(rng, 2.0, 20.0, lambda: rng.uniform(2.0, 20.0))),
            "range_noise_std_m": 0.0 if rng.random() < 0.3 else _r(_edge_or(rng, 0.0, 0.05, lambda: rng.uniform(0.0, 0.05)), 5),
            "dropout_prob": 0.0 if rng.random() < 0.3 else _r(_edge_or(rng, 0.0, 0.2, lambda: rng.uniform(0.0, 0.2))),
        }
        overrides["robot"] = {"radius_m": _r(_edge_or(rng, 0.1, 0.3, lambda: rng.uniform(0.1, 0.3))),
                              "step_length_m": _r(_edge_or(rng, 0.1, 0.5, lambda: rng.uniform(0.1, 0.5)))}
        overrides["window_cells"] = 16 * int(_edge_or(rng, 4, 16, lambda: rng.integers(4, 17)))
        overrides["overview_cells"] = int(_edge_or(rng, 32, 256, lambda: rng.integers(32, 257)))
        overrides["predict_every_steps"] = int(rng.integers(1, 11))
        overrides["start_mode"] = str(rng.choice(["published", "random"], p=[0.7, 0.3]))
        overrides["unknown_cost"] = _r(rng.uniform(0.0, 5.0))
        overrides["goal_tolerance_m"] = _r(rng.uniform(0.1, 0.6))
        overrides["frontier_check_every_steps"] = int(rng.integers(1, 31))
        overrides["coverage_target"] = 1.0 if rng.random() < 0.9 else _r(rng.uniform(0.05, 0.6))
        if kind in SMALL_MAP_KINDS and rng.random() < 0.3:
            overrides["resolution_m"] = 0.05
    budget_cap = max(1, max_steps // 2) if map_info["large"] else max_steps
    budget = int(rng.integers(min(MIN_STEP_BUDGET, budget_cap), budget_cap + 1))
    if not registered and rng.random() < 0.15:  # the env's own truncation within the budget
        overrides["max_steps"] = int(rng.integers(1, budget + 1))

    policy_config: dict[str, Any] = {}
    if policy == "mapex":
        policy_config["variant"] = str(rng.choice(["mapex", "raycast"], p=[0.7, 0.3]))
    return {
        "index": int(index),
        "soak_seed": int(seed),
        "max_steps_bound": int(max_steps),
        "seed": int(rng.integers(0, 2**31 - 1)),
        "env_id": env_id,
        "map": map_info,
        "policy": policy,
        "policy_config": policy_config,
        "registered_config": registered,
        "config": overrides,
        "step_budget": budget,
    }


# ---------------------------------------------------------------------- what the draw provokes on purpose
@dataclasses.dataclass(frozen=True)
class ProvokedError:
    """An exception the draw provokes on purpose: class name, message pattern, phase, and the drawn field that provokes it."""

    name: str
    exception: str
    pattern: str
    phase: str
    provoked_by: str
    drew_it: Callable[[dict[str, Any]], bool]

    def matches(self, spec: dict[str, Any], phase: str, exc: BaseException) -> bool:
        """True when ``exc``, raised in ``phase`` of the episode ``spec``, is this one (class, message and the drawn cause)."""
        return (phase == self.phase and type(exc).__name__ == self.exception
                and re.search(self.pattern, str(exc)) is not None and self.drew_it(spec))


def drew_a_wider_robot(spec: dict[str, Any]) -> bool:
    """The episode drew a robot radius above its env id's registered one (the radius published starts are chosen for)."""
    from senseexpo_gym.evaluation.runner import env_config_for

    radius = spec.get("config", {}).get("robot", {}).get("radius_m")
    return isinstance(radius, (int, float)) and radius > env_config_for(spec["env_id"], {}).robot.radius_m


#: Map files of the data root that the library refuses by design, drawn like every other file of their collection so
#: that the refusal (a ``MapFormatError`` naming the file and the field) is exercised: path relative to the data root.
REFUSED_MAP_FILES = {
    "kth/xml/A0043003/50045944.xml": "its <Scale> RealDistance is -1 (the floor the dataset and RL map pool list as unusable)",
}


def drew_a_refused_map_file(spec: dict[str, Any]) -> bool:
    """The episode drew one of :data:`REFUSED_MAP_FILES` (through its collection or as a map file)."""
    return spec.get("map", {}).get("path") in REFUSED_MAP_FILES


#: The exceptions the soak provokes (:func:`run_episode` records them as ``provoked``); any other is a failure.
PROVOKED_ERRORS = (
    ProvokedError("start_narrower_than_robot", "StartPoseError",
                  r"start pose \(.*\) has [0-9.]+ m clearance to the nearest wall, the robot's radius is [0-9.]+ m", "reset",
                  "a drawn robot radius (up to 0.3 m) wider than a published start pose's clearance to the walls", drew_a_wider_robot),
    ProvokedError("no_start_for_robot", "StartPoseError",
                  r"no free cell with [0-9.]+ m clearance lies in the region a [0-9.]+ m disk can drive through", "reset",
                  "a drawn robot radius too wide for every random start candidate's drivable region", drew_a_wider_robot),
    ProvokedError("refused_map_file", "MapFormatError", r"<Scale> field 'RealDistance' must be a positive number", "reset",
                  "a drawn map file the library refuses by design (REFUSED_MAP_FILES)", drew_a_refused_map_file),
)


def provoked_error(spec: dict[str, Any], phase: str, exc: BaseException) -> ProvokedError | None:
    """The :data:`PROVOKED_ERRORS` entry ``exc`` (raised in ``phase`` of episode ``spec``) is, or None: a failure."""
    return next((entry for entry in PROVOKED_ERRORS if entry.matches(spec, phase, exc)), None)


# ---------------------------------------------------------------------- the checks
class Violation(Exception):
    """A checked invariant does not hold: ``kind`` names it (module docstring), the message says where."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(f"{kind}: {message}")
        self.kind = kind
        self.message = message


def disk_violations(grid, x_m: float, y_m: float, radius_m: float) -> list[tuple[str, str]]:
    """``outside_map`` / ``wall_overlap`` when the disk of radius ``radius_m - 1e-6`` at (x, y) leaves ``grid`` or meets a non-FREE cell."""
    from senseexpo_gym.core.grid import FREE

    cells = grid.cells
    h, w = cells.shape
    res = grid.resolution_m
    row, col = grid.world_to_cell(x_m, y_m)
    rad = (radius_m - DISK_TOLERANCE_M) / res
    found = []
    margin = min(col, w - col, row, h - row)
    if not margin >= rad:
        found.append(("outside_map", f"disk at ({x_m:.6f}, {y_m:.6f}) m, radius {radius_m} m: "
                                     f"{margin * res:.6f} m from the map edge (map {h} x {w} cells at {res} m)"))
    r0, r1 = max(int(math.floor(row - rad)), 0), min(int(math.floor(row + rad)) + 1, h)
    c0, c1 = max(int(math.floor(col - rad)), 0), min(int(math.floor(col + rad)) + 1, w)
    if r1 <= r0 or c1 <= c0:
        return found
    blocked = cells[r0:r1, c0:c1] != FREE
    if blocked.any():
        rows = np.arange(r0, r1, dtype=float)
        cols = np.arange(c0, c1, dtype=float)
        dy = np.maximum(np.maximum(rows - row, row - (rows + 1.0)), 0.0)  # centre to each cell square, in cells
        dx = np.maximum(np.maximum(cols - col, col - (cols + 1.0)), 0.0)
        d2 = dy[:, None] ** 2 + dx[None, :] ** 2
        hit = blocked & (d2 < rad * rad)
        if hit.any():
            k = int(np.argmin(np.where(hit, d2, np.inf)))
            rr, cc = divmod(k, c1 - c0)
            found.append(("wall_overlap", f"disk at ({x_m:.6f}, {y_m:.6f}) m, radius {radius_m} m: non-free cell "
                                          f"({r0 + rr}, {c0 + cc}) (code {int(cells[r0 + rr, c0 + cc])}) is "
                                          f"{math.sqrt(d2.flat[k]) * res:.6f} m from the centre"))
    return found


def belief_violations(grid, observed: np.ndarray, gt_free: np.ndarray | None = None) -> list[tuple[str, str]]:
    """``wall_observed_free`` (a ground-truth OCCUPIED cell observed FREE) and ``belief_mismatch`` (other contradictions)."""
    from senseexpo_gym.core.grid import FREE, OCCUPIED

    cells = grid.cells
    if observed.shape != cells.shape:
        return [("belief_mismatch", f"observed map shape {observed.shape} differs from the ground truth's {cells.shape}")]
    gt_free = cells == FREE if gt_free is None else gt_free
    found = []
    seen_free = observed == FREE
    bad_free = seen_free & ~gt_free
    if bad_free.any():
        walls = bad_free & (cells == OCCUPIED)
        for kind, mask, what in (("wall_observed_free", walls, "OCCUPIED"), ("belief_mismatch", bad_free & ~walls, "UNKNOWN")):
            if mask.any():
                rows, cols = np.nonzero(mask)
                found.append((kind, f"{rows.size} ground-truth {what} cell(s) observed FREE, e.g. ({rows[0]}, {cols[0]})"))
    bad_occupied = (observed == OCCUPIED) & gt_free
    if bad_occupied.any():
        rows, cols = np.nonzero(bad_occupied)
        found.append(("belief_mismatch", f"{rows.size} ground-truth FREE cell(s) observed OCCUPIED, e.g. ({rows[0]}, {cols[0]})"))
    if observed.dtype != np.uint8 or int(observed.max()) > int(OCCUPIED) or (observed.min() < FREE):
        found.append(("belief_mismatch", f"observed map holds codes outside FREE/UNKNOWN/OCCUPIED (dtype {observed.dtype})"))
    return found


def state_violations(grid, observed: np.ndarray, x_m: float, y_m: float, radius_m: float,
                     gt_free: np.ndarray | None = None) -> list[tuple[str, str]]:
    """Every per-step world check on one state: the robot disk against the walls, the observed map against the ground truth."""
    return disk_violations(grid, x_m, y_m, radius_m) + belief_violations(grid, observed, gt_free)


def metric_violations(info: dict[str, Any], previous_coverage: float | None = None) -> list[tuple[str, str]]:
    """``metric_range`` for a metric outside [0, 1] (or missing); ``coverage_decreased`` when coverage shrank."""
    from senseexpo_gym.metrics import METRIC_NAMES

    found = []
    for name in METRIC_NAMES:
        value = info.get(name)
        if not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
            found.append(("metric_range", f"info[{name!r}] = {value!r}"))
    coverage = info.get("coverage")
    if previous_coverage is not None and isinstance(coverage, float) and coverage < previous_coverage:
        found.append(("coverage_decreased", f"coverage {previous_coverage!r} -> {coverage!r}"))
    return found


def recount_violations(grid, view, info: dict[str, Any], region: np.ndarray | None = None) -> list[tuple[str, str]]:
    """``metric_recount`` when info's metrics differ from the whole-map reference; ``predicted_map`` when it breaks its contract."""
    from senseexpo_gym.core.grid import FREE, OCCUPIED
    from senseexpo_gym.metrics import METRIC_NAMES, reference_metrics

    found = []
    ref = reference_metrics(grid, view.observed, view.predicted, region=region)
    for name in METRIC_NAMES:
        want = float(ref.values[name])
        got = info.get(name)
        if not isinstance(got, (int, float)) or not abs(got - want) <= METRIC_TOLERANCE:
            found.append(("metric_recount", f"info[{name!r}] = {got!r}, whole-map recount {want!r} (counts {ref.counts})"))
    predicted = np.asarray(view.predicted)
    if not np.all(np.isfinite(predicted)) or predicted.min() < 0 or predicted.max() > 1:
        found.append(("predicted_map", f"predicted map outside [0, 1] or not finite (min {predicted.min()}, max {predicted.max()})"))
    elif np.any(predicted[view.observed == FREE] != 0) or np.any(predicted[view.observed == OCCUPIED] != 1):
        found.append(("predicted_map", "an observed cell is not certain in the predicted map (free 0, occupied 1)"))
    return found


class EpisodeChecker:
    """Runs every check of the module docstring on one env's episode, raising :class:`Violation` at the first broken one."""

    def __init__(self, env) -> None:
        from senseexpo_gym.core.grid import FREE
        from senseexpo_gym.metrics import reference_evaluation_region

        self.env = env
        self.base = env.unwrapped
        self.grid = self.base.grid
        self.gt_free = self.grid.cells == FREE
        self.region = reference_evaluation_region(self.grid)
        self.previous_coverage: float | None = None

    def step(self, observation: dict, info: dict, recount: bool = False) -> None:
        view = self.base.planner_view()
        found = state_violations(self.grid, view.observed, view.pose.x_m, view.pose.y_m, view.robot_radius_m, self.gt_free)
        found += metric_violations(info, self.previous_coverage)
        if not self.env.observation_space.contains(observation):
            found.append(("observation_space", _space_mismatch(self.env.observation_space, observation)))
        if recount:
            found += recount_violations(self.grid, view, info, self.region)
        if found:
            kind, message = found[0]
            more = f" (+{len(found) - 1} more: {', '.join(k for k, _ in found[1:])})" if len(found) > 1 else ""
            raise Violation(kind, message + more)
        self.previous_coverage = info.get("coverage")


def _space_mismatch(space, observation: Any) -> str:
    """Which key of a Dict observation is outside its box (shape, dtype, bounds)."""
    if not isinstance(observation, dict):
        return f"observation is a {type(observation).__name__}, not a dict"
    if set(observation) != set(space.spaces):
        return f"observation keys {sorted(observation)} != space keys {sorted(space.spaces)}"
    for key, sub in space.spaces.items():
        value = np.asarray(observation[key])
        if not sub.contains(value):
            return (f"observation[{key!r}]: shape {value.shape} dtype {value.dtype} range "
                    f"[{value.min() if value.size else None}, {value.max() if value.size else None}] not in {sub}")
    return "observation not in observation_space"


# ---------------------------------------------------------------------- one episode
def run_episode(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one drawn episode with every check; returns its JSON record (never raises, except KeyboardInterrupt)."""
    import gymnasium as gym

    import senseexpo_gym  # noqa: F401  (registers the env ids)
    from senseexpo_gym.evaluation.runner import PolicySpec, make_episode_policy

    record = dict(spec)
    record.update(status="ok", provoked=None, failure_kind=None, failure_step=None, message=None, steps=0, termination=None, metrics=None)
    phase, step = "make", 0
    env = None
    t0 = time.perf_counter()
    try:
        if spec["config"].get("predictor") == SHIPPED_PREDICTOR:
            _one_torch_thread()
        env = gym.make(spec["env_id"], **spec["config"])
        phase = "reset"
        try:
            observation, info = env.reset(seed=spec["seed"])
        except Exception as exc:  # noqa: BLE001 - only a listed, provoked one is not a failure
            provoked = provoked_error(spec, phase, exc)
            if provoked is None:
                raise
            record.update(status="provoked", provoked=provoked.name, message=f"{type(exc).__name__}: {exc}")
            return record
        record["map"] = {**record["map"], "name": env.unwrapped.grid.name, "shape": list(env.unwrapped.grid.shape)}
        phase = "check"
        checker = EpisodeChecker(env)
        checker.step(observation, info, recount=True)
        phase = "policy"
        policy = make_episode_policy(PolicySpec(spec["policy"], dict(spec["policy_config"])), env)
        policy.reset(spec["seed"])
        termination = "budget"
        while step < spec["step_budget"]:
            phase = "act"
            action = policy.act(observation, info)  # a done policy holds; the env then terminates
            phase = "step"
            observation, reward, terminated, truncated, info = env.step(action)
            step += 1
            phase = "check"
            if not math.isfinite(reward):
                raise Violation("reward", f"reward {reward!r} is not finite")
            if info.get("step") != step:
                raise Violation("step_count", f"info['step'] = {info.get('step')!r} after {step} steps")
            checker.step(observation, info)
            if terminated or truncated:
                termination = "terminated" if terminated else "truncated"
                break
        phase = "final check"
        checker.step(observation, info, recount=True)
        record.update(termination=termination, metrics={k: float(info[k]) for k in _metric_names()})
    except Violation as exc:
        record.update(status="failed", failure_kind=exc.kind, failure_step=step, message=exc.message)
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # noqa: BLE001 - a crash is a failure of this episode, recorded with where it happened
        frames = traceback.extract_tb(exc.__traceback__)[-3:]
        where = " <- ".join(f"{Path(f.filename).name}:{f.lineno} {f.name}" for f in reversed(frames))
        record.update(status="failed", failure_kind=f"exception:{phase}", failure_step=step,
                      message=f"{type(exc).__name__}: {exc} [{where}]")
    finally:
        record["steps"] = step
        if env is not None:
            try:
                env.close()
            except Exception:  # noqa: BLE001
                pass
        record["wall_s"] = round(time.perf_counter() - t0, 4)
    return record


def _metric_names() -> tuple[str, ...]:
    from senseexpo_gym.metrics import METRIC_NAMES

    return tuple(METRIC_NAMES)


_torch_threads_before: int | None = None


def _one_torch_thread() -> None:
    """The shipped predictor on one torch thread (one core per worker); :func:`run_soak` restores the count at the end."""
    global _torch_threads_before
    if _torch_threads_before is None:
        import torch

        _torch_threads_before = torch.get_num_threads()
        torch.set_num_threads(1)


def _restore_torch_threads() -> None:
    """Put torch's thread count back as it was before the run (the soak may run inside pytest)."""
    global _torch_threads_before
    torch = sys.modules.get("torch")
    if torch is not None and _torch_threads_before is not None:
        torch.set_num_threads(_torch_threads_before)
        _torch_threads_before = None


def _worker(args: tuple[int, int, int]) -> dict[str, Any]:
    seed, index, max_steps = args
    try:
        spec = draw_episode(seed, index, max_steps)
    except Exception as exc:  # noqa: BLE001 - a draw that fails (e.g. missing data) is a failure of its episode
        return {"index": index, "soak_seed": seed, "max_steps_bound": max_steps, "status": "failed",
                "failure_kind": "exception:draw", "failure_step": 0, "message": f"{type(exc).__name__}: {exc}",
                "steps": 0, "wall_s": 0.0}
    return run_episode(spec)


# ---------------------------------------------------------------------- the episodes file
def _json_line(record: dict[str, Any]) -> bytes:
    return (json.dumps(_plain(record), allow_nan=False, separators=(",", ":")) + "\n").encode()


def _plain(value: Any) -> Any:
    """JSON-safe data: numpy scalars to Python, non-finite floats to strings."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def read_episodes(path: Path, repair: bool = True) -> dict[int, dict[str, Any]]:
    """The records of an episodes file by index; a truncated last line (a killed write) is dropped, and removed from the file when ``repair``."""
    if not path.exists():
        return {}
    data = path.read_bytes()
    complete, _, tail = data.rpartition(b"\n")
    if tail:  # no newline at the end: the last write was cut short
        if repair:
            from senseexpo_gym.atomic import atomic_write_bytes

            atomic_write_bytes(path, complete + b"\n" if complete else b"")
    records: dict[int, dict[str, Any]] = {}
    for number, line in enumerate(complete.split(b"\n") if complete else [], start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            index = int(record["index"])
        except (ValueError, KeyError, TypeError) as exc:
            raise SystemExit(f"{path}:{number}: not a soak episode line ({exc}); use another --out") from exc
        records[index] = record
    return records


class EpisodeLog:
    """Appends one record per line: the whole line in one ``write``, then flush and fsync."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def append(self, record: dict[str, Any]) -> None:
        line = _json_line(record)
        written = os.write(self._fd, line)
        if written != len(line):
            raise OSError(f"{self.path}: short write ({written} of {len(line)} bytes)")
        os.fsync(self._fd)

    def close(self) -> None:
        os.close(self._fd)


# ---------------------------------------------------------------------- the run
@dataclasses.dataclass
class SoakResult:
    """What :func:`run_soak` did: every record of the range (by index), the indices run now, and the wall time."""

    records: dict[int, dict[str, Any]]
    ran: list[int]
    wall_s: float
    path: Path

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for _, r in sorted(self.records.items()) if r.get("status") == "failed"]

    def summary(self) -> dict[str, Any]:
        records = [r for _, r in sorted(self.records.items())]
        status = Counter(r.get("status") for r in records)
        n = len(records)
        ran = [self.records[i] for i in self.ran if i in self.records]
        return {
            "episodes": n,
            "steps": sum(int(r.get("steps") or 0) for r in records),
            "ok": status.get("ok", 0),
            "provoked": status.get("provoked", 0),
            "failed": status.get("failed", 0),
            "provoked_share": status.get("provoked", 0) / n if n else 0.0,
            "failures_by_kind": dict(Counter(r.get("failure_kind") for r in records if r.get("status") == "failed")),
            "provoked_by_kind": dict(Counter(r.get("provoked") for r in records if r.get("status") == "provoked")),
            "episode_wall_s_total": round(sum(float(r.get("wall_s") or 0) for r in records), 2),
            "ran_now": len(ran),
            "ran_now_steps": sum(int(r.get("steps") or 0) for r in ran),
            "wall_s": round(self.wall_s, 2),
            "episodes_per_s": round(len(ran) / self.wall_s, 3) if self.wall_s > 0 else None,
            "env_ids": sorted({r["env_id"] for r in records if "env_id" in r}),
            "map_kinds": sorted({r["map"]["kind"] for r in records if "map" in r}),
            "policies": sorted({r["policy"] for r in records if "policy" in r}),
        }


def run_soak(episodes: int, seed: int = 0, start_index: int = 0, out_dir: str | os.PathLike = "runs/soak",
             workers: int = 1, max_steps: int = DEFAULT_MAX_STEPS, progress: bool = True,
             on_record: Callable[[dict[str, Any]], None] | None = None) -> SoakResult:
    """Run (or resume) the episodes ``start_index .. start_index + episodes - 1``; see the module docstring."""
    if episodes < 1 or start_index < 0 or workers < 1 or max_steps < 1:
        raise SystemExit("--episodes, --workers and --max-steps must be >= 1, --start-index >= 0")
    path = Path(out_dir) / EPISODES_FILE
    existing = read_episodes(path)
    for index, record in existing.items():
        if record.get("soak_seed") != seed or record.get("max_steps_bound") != max_steps:
            raise SystemExit(f"{path}: episode {index} was run with --seed {record.get('soak_seed')} --max-steps "
                             f"{record.get('max_steps_bound')}, not --seed {seed} --max-steps {max_steps}; use another --out")
    wanted = range(start_index, start_index + episodes)
    for index in wanted:  # a file from another version of the draw (or other data) must not be mixed in
        if index in existing and not _same_draw(existing[index], draw_episode(seed, index, max_steps)):
            raise SystemExit(f"{path}: episode {index} was drawn differently (another soak version or data root); use another --out")
    todo = [i for i in wanted if existing.get(i, {}).get("status") not in STATUSES]  # missing, or of an older status
    records = {i: existing[i] for i in wanted if existing.get(i, {}).get("status") in STATUSES}
    from tqdm import tqdm

    log = EpisodeLog(path)
    status: Counter = Counter(r.get("status") for r in records.values())
    t0 = time.perf_counter()
    try:
        with tqdm(total=len(wanted), initial=len(records), disable=not progress, desc="soak", unit="ep", dynamic_ncols=True) as bar:
            for record in _results(todo, seed, max_steps, workers):
                log.append(record)
                records[int(record["index"])] = record
                status[record.get("status")] += 1
                bar.update(1)
                bar.set_postfix(ok=status["ok"], provoked=status["provoked"], failed=status["failed"], refresh=False)
                if on_record is not None:
                    on_record(record)
    finally:
        log.close()
        _restore_torch_threads()
    return SoakResult(records, todo, time.perf_counter() - t0, path)


def _same_draw(record: dict[str, Any], spec: dict[str, Any]) -> bool:
    """True when a stored record holds the episode ``spec`` describes (the map entry may carry the loaded map's name and shape)."""
    stored = _plain(record)
    for key, value in _plain(spec).items():
        if key == "map":
            if any(stored.get("map", {}).get(k) != v for k, v in value.items()):
                return False
        elif stored.get(key) != value:
            return False
    return True


def _results(todo: Sequence[int], seed: int, max_steps: int, workers: int) -> Iterable[dict[str, Any]]:
    jobs = [(seed, i, max_steps) for i in todo]
    if workers == 1 or len(jobs) <= 1:
        for job in jobs:
            yield _worker(job)
        return
    import concurrent.futures
    import multiprocessing

    script_dir = str(Path(__file__).resolve().parent)
    if script_dir not in sys.path:  # spawned workers import this module by name
        sys.path.append(script_dir)
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=context) as pool:
        yield from _as_completed(pool, jobs)


def _as_completed(pool, jobs: list[tuple[int, int, int]]) -> Iterable[dict[str, Any]]:
    import concurrent.futures

    futures = {pool.submit(_worker, job): job for job in jobs}
    for future in concurrent.futures.as_completed(futures):
        yield future.result()


def _provoked_text(counts: dict[str, int]) -> str:
    by_name = {entry.name: entry.provoked_by for entry in PROVOKED_ERRORS}
    return "; ".join(f"{name} {count} ({by_name.get(name, 'not listed')})" for name, count in sorted(counts.items())) or "none"


def format_summary(summary: dict[str, Any]) -> str:
    lines = [
        f"episodes {summary['episodes']} ({summary['ran_now']} run now), steps {summary['steps']}",
        f"ok {summary['ok']}, provoked {summary['provoked']} ({100 * summary['provoked_share']:.1f} %), failed {summary['failed']}",
        f"failures by kind: {summary['failures_by_kind'] or 'none'}",
        f"provoked on purpose (PROVOKED_ERRORS): {_provoked_text(summary['provoked_by_kind'])}",
        f"wall time {summary['wall_s']:.1f} s now ({summary['episodes_per_s']} episodes/s); "
        f"episode wall time summed over the range {summary['episode_wall_s_total']:.1f} s",
        f"covered: {len(summary['env_ids'])} env ids, {len(summary['map_kinds'])} map kinds, {len(summary['policies'])} policies",
    ]
    return "\n".join(lines)


def format_failure(record: dict[str, Any]) -> str:
    """A failed episode in three lines: kind, step, exception type (or violation) and message; the case; the replay command."""
    kind, message = record.get("failure_kind"), record.get("message")
    error = message if str(kind).startswith("exception:") else f"Violation {kind}: {message}"  # an exception's message starts with its type
    case = {key: record.get(key) for key in ("env_id", "map", "policy", "policy_config", "seed", "step_budget", "registered_config", "config")}
    return (f"FAILED #{record['index']} {kind} at step {record.get('failure_step')}: {error}\n"
            f"  case: {json.dumps(_plain(case), sort_keys=True)}\n"
            f"  replay: python benchmarks/soak.py --seed {record.get('soak_seed')} --max-steps {record.get('max_steps_bound')} "
            f"--start-index {record['index']} --episodes 1 --out /tmp/soak-replay-{record['index']}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200, help="how many episodes (indices start-index ..)")
    parser.add_argument("--seed", type=int, default=0, help="soak seed: episode i is drawn from (seed, i)")
    parser.add_argument("--start-index", type=int, default=0, help="first episode index (for slices)")
    parser.add_argument("--out", default="runs/soak", help="folder for episodes.jsonl (resumed when it exists)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes")
    parser.add_argument("--max-steps", type=int, default=DEFAULT_MAX_STEPS, help="upper bound of the per-episode step budget")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    import senseexpo_gym  # noqa: F401

    result = run_soak(args.episodes, args.seed, args.start_index, args.out, args.workers, args.max_steps, not args.no_progress)
    print(format_summary(result.summary()))
    for record in result.failed:
        print(format_failure(record))
    return 1 if result.failed else 0


if __name__ == "__main__":
    sys.exit(main())
