"""Goal-selection time of every exploration policy on partly explored KTH floors at 0.1 m.

The belief is built with the library's own components: the lidar scans the ground truth from
the published start pose and from random reachable poses nearby (a partly explored floor), the
belief map integrates the scans, the smoothing predictor's local windows are fused into the
predicted map, and the navigator's inflated cost map gives ``cost_weights``. Each policy then
selects a goal from scratch (``select_goal``) several times; the median is reported. Each floor is
measured at an early belief (``--scans`` within 15 m of the start) and at a mid-episode one
(``--mid-scans`` within ``--mid-radius-m``).

Baseline in the same run: the random-frontier policy, i.e. the work every frontier policy
shares (reachability + observed frontier regions); plus, for the path costs, scikit-image's
``MCP_Geometric`` whole-map distance field against this library's Dijkstra, and for the env's
per-step frontier count, the incremental ``FrontierTracker`` against a full-map frontier pass.

MapEx section (``--mapex-only`` runs just it): at an early belief (``--scans``) and at a
mid-episode belief (``--mid-scans`` scans within ``--mid-radius-m`` of the start), the default
``variant="mapex"`` (visibility region, straight-line distance) against the earlier
``variant="raycast"`` (250-ray lidar gain, path cost) measured in the same run, both between
refreshes (the cached prediction handed in through ``PlannerView.global_prediction``); and the
global-prediction refresh (:class:`~senseexpo_gym.predictors.global_prediction.GlobalPredictionService`)
after ``--refresh-scans`` further scans near the robot: every tile re-predicted vs the tile cache
(only tiles whose observed content changed), with the smoothing predictor and with
``--mapex-predictor`` (default ``lama-s``; ``none`` skips it).

Usage: ``python benchmarks/bench_policies.py [--floors 50015847 50052750] [--scans 12] [--repeats 7]``
       ``python benchmarks/bench_policies.py --mapex-only --floors 50015847 50010535_PLAN2``
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time
from pathlib import Path

import numpy as np

from senseexpo_gym.core.belief import BeliefMap
from senseexpo_gym.core.frontiers import FrontierTracker, frontier_mask
from senseexpo_gym.core.grid import FREE, Pose, components_containing
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.loaders.kth_grid import load_kth_grid
from senseexpo_gym.policies import make_policy
from senseexpo_gym.policies.path_costs import path_cost_field_m
from senseexpo_gym.predictors.global_prediction import GlobalPredictionService
from senseexpo_gym.predictors.heuristic import SmoothingPredictor
from senseexpo_gym.robot.costmap import InflatedCostMap
from senseexpo_gym.sensors.lidar import Lidar, LidarConfig

RESOLUTION_M = 0.1
ROBOT_RADIUS_M = 0.2
WINDOW_CELLS = 256
BUDGET_MS = 50.0


def data_root() -> Path:
    env = os.environ.get("SENSEEXPO_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "maps"


def partly_explored_view(floor: str, scans: int, seed: int = 0, radius_m: float = 15.0, extra_scans: int = 0):
    """A PlannerView of a KTH floor after ``scans`` lidar scans within ``radius_m`` of its first start pose, and the explored fraction.

    With ``extra_scans`` > 0, returns ``(view, explored, later_view)``: ``later_view`` after that
    many further scans within 3 m of the last pose (what ``refresh_every_steps`` steps add).
    """
    grid = load_kth_grid(data_root() / "kth" / "grids" / floor, RESOLUTION_M)
    rng = np.random.default_rng(seed)
    lidar = Lidar(LidarConfig(), grid)
    belief = BeliefMap.for_grid(grid)
    predictor = SmoothingPredictor()
    start = grid.start_poses[0]
    start_rc = grid.cell_of(start.x_m, start.y_m)
    reachable = np.argwhere(components_containing(grid.free_mask, [start_rc]))
    near = reachable[np.hypot(*(reachable - np.array(start_rc)).T) * RESOLUTION_M < radius_m]
    poses = [start] + [grid.cell_to_world(r + 0.5, c + 0.5) + (0.0,) for r, c in near[rng.choice(len(near), scans - 1)]]
    costmap = InflatedCostMap(grid.shape, RESOLUTION_M, ROBOT_RADIUS_M, unknown_cost=2.0)

    def scan(pose_list) -> PlannerView:
        for pose in pose_list:
            lidar.scan_into(belief, pose, rng)
            centre = grid.cell_of(pose[0], pose[1])
            window = belief.local_window(centre, WINDOW_CELLS)[None]
            belief.fuse_prediction(centre, predictor(window)[0])
        costmap.full_update(belief.observed)
        x_m, y_m = pose_list[-1][0], pose_list[-1][1]
        return PlannerView(belief.observed.copy(), belief.predicted.copy(), costmap.weights.copy(), Pose(x_m, y_m, 0.0), RESOLUTION_M,
                           grid.origin_m, LidarConfig().max_range_m, ROBOT_RADIUS_M, step=100)

    view = scan(poses)
    explored = belief.observed_coverage_cells / max(belief.coverage_cells, 1)
    if extra_scans <= 0:
        return view, explored
    last_rc = np.array(grid.cell_of(poses[-1][0], poses[-1][1]))
    close = reachable[np.hypot(*(reachable - last_rc).T) * RESOLUTION_M < 3.0]
    later = scan([grid.cell_to_world(r + 0.5, c + 0.5) + (0.0,) for r, c in close[rng.choice(len(close), extra_scans)]])
    later = dataclasses.replace(later, step=view.step + 10)
    return view, explored, later


def median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def bench_floor(floor: str, scans: int, repeats: int, radius_m: float = 15.0) -> None:
    view, explored = partly_explored_view(floor, scans, radius_m=radius_m)
    h, w = view.shape
    print(f"\nfloor {floor}: {h} x {w} cells at {RESOLUTION_M} m, {explored:.0%} of the coverage region observed, "
          f"{int((view.observed == FREE).sum())} observed free cells")
    predictor = SmoothingPredictor()
    timings: dict[str, float] = {}
    for name in ("random_frontier", "nearest_frontier", "senseexpo_frontier", "mapex"):
        # MapEx reads the prediction handed in by the view: goal selection between refreshes (the common case).
        policy = make_policy(name, predictor=predictor, **({"use_env_global_prediction": True} if name == "mapex" else {}))
        allowed = policy._allowed_mask(view)
        select_view = view

        def select() -> None:
            policy.reset(0)
            policy._allowed_mask(select_view)
            goal = policy.select_goal(select_view, allowed)
            assert goal is not None, f"{name} found no goal on {floor}"

        if name == "mapex":
            service = policy.prediction_service

            def full_refresh():
                service.reset(0)  # no tile cache: every tile re-predicted
                return service.refresh(view.observed, view.step)

            refresh_ms = median_ms(full_refresh, max(2, repeats // 3))
            cached = full_refresh()
            select_view = dataclasses.replace(view, global_prediction=lambda: cached)
            print(f"  mapex global prediction refresh (every {policy.config.refresh_every_steps} steps, "
                  f"{-(-h // WINDOW_CELLS) * -(-w // WINDOW_CELLS)} tiles, smoothing predictor): {refresh_ms:7.1f} ms")
        select()  # warm-up (numba compile, imports)
        timings[name] = median_ms(select, repeats)
    base = timings["random_frontier"]
    for name, ms in timings.items():
        flag = "ok" if ms < BUDGET_MS else f"OVER the {BUDGET_MS:.0f} ms budget"
        print(f"  {name:20s} goal selection {ms:7.1f} ms   x{ms / base:5.2f} vs random_frontier baseline   {flag}")

    tracker = FrontierTracker(view.shape)
    tracker.reset(view.observed)
    r, c = view.robot_cell
    for side in (60, 400):  # a lidar update window: a few metres, or a whole 20 m scan
        window = (r - side // 2, r + side // 2, c - side // 2, c + side // 2)
        incremental_ms = median_ms(lambda: tracker.update(view.observed, window), 20)
        full_ms = median_ms(lambda: int(frontier_mask(view.observed).sum()), 20)
        print(f"  FrontierTracker.update on a {side} x {side} window: {incremental_ms:6.3f} ms vs full frontier pass "
              f"{full_ms:6.3f} ms (x{full_ms / incremental_ms:4.1f} faster)")

    from skimage.graph import MCP_Geometric

    weights64 = view.cost_weights.astype(np.float64)
    mcp_ms = median_ms(lambda: MCP_Geometric(weights64).find_costs([view.robot_cell]), max(2, repeats // 2))
    ours_ms = median_ms(lambda: path_cost_field_m(view.cost_weights, view.robot_cell, RESOLUTION_M), max(2, repeats // 2))
    print(f"  whole-map path-cost field: numba Dijkstra {ours_ms:6.1f} ms vs skimage MCP_Geometric {mcp_ms:6.1f} ms "
          f"(x{mcp_ms / ours_ms:4.2f} faster); policies stop it early at their targets")


def bench_mapex(floor: str, scans: int, radius_m: float, refresh_scans: int, repeats: int, predictor_name: str) -> None:
    """MapEx goal selection: variant "mapex" vs the earlier "raycast", and tile-cached vs full global-prediction refreshes."""
    from senseexpo_gym.policies.mapex import MapExConfig, MapExPolicy

    view, explored, later = partly_explored_view(floor, scans, radius_m=radius_m, extra_scans=refresh_scans)
    h, w = view.shape
    tiles = -(-h // WINDOW_CELLS) * -(-w // WINDOW_CELLS)
    print(f"\nfloor {floor} (MapEx): {h} x {w} cells, {scans} scans within {radius_m:.0f} m: {explored:.0%} of the coverage region observed")
    smoothing = SmoothingPredictor()
    timings: dict[str, float] = {}
    for variant in ("raycast", "mapex"):
        policy = MapExPolicy(smoothing, MapExConfig(variant=variant, use_env_global_prediction=True))
        cached = policy.prediction_service.refresh(view.observed, view.step)
        # goal selection between refreshes (the common case): the cached prediction handed in by the view
        cached_view = dataclasses.replace(view, global_prediction=lambda cached=cached: cached)
        allowed = policy._allowed_mask(view)
        count = len(policy.candidates(view, allowed))

        def select() -> None:
            policy.reset(0)
            policy._allowed_mask(cached_view)
            assert policy.select_goal(cached_view, allowed) is not None, f"mapex/{variant} found no goal on {floor}"

        select()  # warm-up (numba compile)
        timings[variant] = median_ms(select, repeats)
        flag = "ok" if timings[variant] < BUDGET_MS else f"OVER the {BUDGET_MS:.0f} ms budget"
        print(f"  variant={variant:8s} goal selection {timings[variant]:7.1f} ms  ({count} candidate regions, "
              f"distance={policy.config.distance_mode})   {flag}")
    print(f"  variant=mapex vs variant=raycast: x{timings['raycast'] / timings['mapex']:.1f} faster")

    members = [("smoothing", smoothing)]
    if predictor_name != "none":
        from senseexpo_gym.predictors.registry import make_predictor

        members.append((predictor_name, make_predictor(predictor_name)))
    for name, predictor in members:
        config = MapExConfig()
        settings = {"window_cells": config.window_cells, "uncertainty": config.uncertainty, "mc_dropout_samples": config.mc_dropout_samples}
        full = GlobalPredictionService(predictor, cache_tiles=False, **settings)
        full_ms = median_ms(lambda: full.refresh(later.observed, later.step), max(2, repeats // 3))
        cached_service = GlobalPredictionService(predictor, cache_tiles=True, **settings)
        times, changed = [], 0
        for _ in range(max(2, repeats // 3)):
            cached_service.reset(0)
            cached_service.refresh(view.observed, view.step)  # the previous refresh
            t = time.perf_counter()
            changed = cached_service.refresh(later.observed, later.step).tiles_predicted
            times.append(time.perf_counter() - t)
        inc_ms = 1e3 * statistics.median(times)
        print(f"  refresh ({name}) after {refresh_scans} more scans: all {tiles} tiles {full_ms:7.1f} ms vs tile cache "
              f"({changed} changed tiles) {inc_ms:7.1f} ms (x{full_ms / max(inc_ms, 1e-6):.1f} faster)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--floors", nargs="+", default=["50015847", "50010535_PLAN1", "50052750"])
    parser.add_argument("--scans", type=int, default=12)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--mid-scans", type=int, default=80, help="scans of the mid-episode belief (every policy, and the MapEx section)")
    parser.add_argument("--mid-radius-m", type=float, default=45.0, help="scan poses within this distance of the start (mid-episode belief)")
    parser.add_argument("--refresh-scans", type=int, default=5, help="scans between two refreshes of the MapEx prediction")
    parser.add_argument("--mapex-predictor", default="lama-s", help="predictor for the refresh timing besides smoothing; 'none' skips it")
    parser.add_argument("--mapex-only", action="store_true", help="run only the MapEx section")
    args = parser.parse_args()
    for floor in args.floors:
        if not args.mapex_only:
            bench_floor(floor, args.scans, args.repeats)
            bench_floor(floor, args.mid_scans, args.repeats, args.mid_radius_m)
        bench_mapex(floor, args.scans, 15.0, args.refresh_scans, args.repeats, "none")
        bench_mapex(floor, args.mid_scans, args.mid_radius_m, args.refresh_scans, args.repeats, args.mapex_predictor)


if __name__ == "__main__":
    main()
