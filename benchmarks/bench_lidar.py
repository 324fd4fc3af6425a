"""Lidar + belief update throughput on real KTH floors, against a vectorised numpy ray caster run in the same process.

Measures, per floor, over many random free poses (720 beams, 20 m range, 0.1 m cells):

* ``scan``        - ``Lidar.scan`` alone;
* ``scan_into``   - the fused scan + belief update (``Lidar.scan_into``), one belief accumulating;
* ``scan+integ``  - ``Lidar.scan`` followed by ``BeliefMap.integrate_scan`` (the unfused path);
* ``numpy``       - baseline: a vectorised fixed-step numpy sampler (0.25-cell steps, so not even
  exact) that casts the same beams and marks the same kind of belief (free before the hit,
  the hit cell occupied), on fewer poses.

Timings are CPU time of this single-threaded process (``time.process_time``: the machine may be
shared); wall-clock figures are printed alongside. Also reports the first-call (compile or
cache-load) time in a fresh subprocess, with ``--cold`` in an empty numba cache.

    python benchmarks/bench_lidar.py [--floors 50015847 50052750] [--poses 2000] [--cold]
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from senseexpo_gym.core.belief import BeliefMap  # noqa: E402
from senseexpo_gym.core.grid import FREE, OCCUPIED, OccupancyGrid, Pose  # noqa: E402
from senseexpo_gym.loaders import load_map  # noqa: E402
from senseexpo_gym.sensors import Lidar, LidarConfig  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[1]
BASELINE_STEP_CELLS = 0.25


def data_root() -> Path:
    return Path(os.environ.get("SENSEEXPO_DATA", REPO_ROOT.parent / "shared" / "maps"))


def random_poses(grid: OccupancyGrid, count: int, rng: np.random.Generator) -> list[Pose]:
    free = np.argwhere(grid.cells == FREE)
    picks = free[rng.choice(len(free), size=count, replace=count > len(free))]
    return [Pose(*grid.cell_to_world(r + rng.random(), c + rng.random()), rng.uniform(-math.pi, math.pi))
            for r, c in picks]


class NumpyBaseline:
    """Vectorised fixed-step ray sampler with the same beam layout and belief marking (the baseline)."""

    def __init__(self, config: LidarConfig, grid: OccupancyGrid) -> None:
        self.grid = grid
        self.blocking = np.pad(grid.cells != FREE, 1, constant_values=True)
        self.t = np.arange(0.0, config.max_range_m / grid.resolution_m, BASELINE_STEP_CELLS)
        n = config.num_beams
        self.offsets = (np.arange(n) - n // 2) * (2 * math.pi / n)
        self.max_range_m = config.max_range_m

    def scan(self, pose: Pose, observed: np.ndarray | None = None) -> np.ndarray:
        row0, col0 = self.grid.world_to_cell(pose.x_m, pose.y_m)
        angles = pose.heading_rad + self.offsets
        rows = np.floor(row0 - np.sin(angles)[:, None] * self.t).astype(np.int64) + 1
        cols = np.floor(col0 + np.cos(angles)[:, None] * self.t).astype(np.int64) + 1
        h, w = self.blocking.shape
        np.clip(rows, 0, h - 1, out=rows)
        np.clip(cols, 0, w - 1, out=cols)
        blocked = self.blocking[rows, cols]
        hit = blocked.any(axis=1)
        first = np.where(hit, blocked.argmax(axis=1), len(self.t))
        ranges = np.where(hit, self.t[np.minimum(first, len(self.t) - 1)] * self.grid.resolution_m, self.max_range_m)
        if observed is not None:
            before = np.arange(len(self.t))[None, :] < first[:, None]
            observed[rows[before] - 1, cols[before] - 1] = FREE
            beam = np.nonzero(hit)[0]
            hr, hc = rows[beam, first[beam]] - 1, cols[beam, first[beam]] - 1
            on_map = (hr >= 0) & (hr < h - 2) & (hc >= 0) & (hc < w - 2)
            observed[hr[on_map], hc[on_map]] = OCCUPIED
        return ranges


def timed(fn, items) -> tuple[float, float]:
    """(cpu_s, wall_s) of calling ``fn`` on every item."""
    cpu, wall = time.process_time(), time.perf_counter()
    for item in items:
        fn(item)
    return time.process_time() - cpu, time.perf_counter() - wall


def first_call_seconds(floor: str, cold: bool) -> float:
    """Seconds for import + the first scan, scan_into and integrate_scan in a fresh interpreter."""
    code = (
        "import time; t = time.perf_counter()\n"
        "import numpy as np\n"
        "from senseexpo_gym.core.belief import BeliefMap\n"
        "from senseexpo_gym.loaders import load_map\n"
        "from senseexpo_gym.sensors import Lidar, LidarConfig\n"
        f"g = load_map({str(data_root() / 'kth' / 'grids' / floor)!r}, resolution_m=0.1)\n"
        "t0 = time.perf_counter()\n"
        "l = Lidar(LidarConfig(), g); b = BeliefMap.for_grid(g); p = g.start_poses[0]; rng = np.random.default_rng(0)\n"
        "s = l.scan(p, rng); l.scan_into(b, p, rng); b.integrate_scan(p, s)\n"
        "print(time.perf_counter() - t0)\n"
    )
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as cache:
        if cold:
            env["NUMBA_CACHE_DIR"] = cache
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def bench_floor(floor: str, n_poses: int, n_baseline: int) -> dict:
    grid = load_map(data_root() / "kth" / "grids" / floor, resolution_m=0.1)
    config = LidarConfig()
    lidar = Lidar(config, grid)
    rng = np.random.default_rng(0)
    poses = random_poses(grid, n_poses, rng)
    # warm up (compiled code is loaded from numba's cache on the first call)
    warm = BeliefMap.for_grid(grid)
    lidar.scan(poses[0], rng)
    lidar.scan_into(warm, poses[0], rng)
    warm.integrate_scan(poses[0], lidar.scan(poses[0], rng))

    mean_range_cells = float(np.mean([lidar.scan(p, rng).ranges_m.mean() for p in poses[:200]]) / grid.resolution_m)
    scan_cpu, scan_wall = timed(lambda p: lidar.scan(p, rng), poses)
    fused = BeliefMap.for_grid(grid)
    fused_cpu, fused_wall = timed(lambda p: lidar.scan_into(fused, p, rng), poses)
    replay = BeliefMap.for_grid(grid)
    replay_cpu, _ = timed(lambda p: replay.integrate_scan(p, lidar.scan(p, rng)), poses)

    baseline = NumpyBaseline(config, grid)
    base_poses = poses[:n_baseline]
    base_scan_cpu, _ = timed(baseline.scan, base_poses)
    observed = np.ones(grid.shape, dtype=np.uint8)
    base_fused_cpu, _ = timed(lambda p: baseline.scan(p, observed), base_poses)

    rays = n_poses * config.num_beams
    base_rays = n_baseline * config.num_beams
    return {
        "floor": floor, "shape": grid.shape, "mean_range_cells": mean_range_cells,
        "scan_us": scan_cpu / n_poses * 1e6, "scan_rays_s": rays / scan_cpu, "scan_wall_rays_s": rays / scan_wall,
        "fused_us": fused_cpu / n_poses * 1e6, "fused_rays_s": rays / fused_cpu, "fused_wall_rays_s": rays / fused_wall,
        "replay_us": replay_cpu / n_poses * 1e6, "replay_rays_s": rays / replay_cpu,
        "base_scan_rays_s": base_rays / base_scan_cpu, "base_fused_rays_s": base_rays / base_fused_cpu,
        "coverage_observed": fused.observed_coverage_cells / max(fused.coverage_cells, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--floors", nargs="+", default=["50015847", "50010535_PLAN1", "50052750"])
    parser.add_argument("--poses", type=int, default=2000)
    parser.add_argument("--baseline-poses", type=int, default=100)
    parser.add_argument("--cold", action="store_true", help="also time the first call with an empty numba cache")
    args = parser.parse_args()

    print(f"720 beams, 20 m, 0.1 m cells, {args.poses} random free poses per floor (baseline: {args.baseline_poses});"
          " CPU time, one thread; range = mean measured range in cells; x = speed-up over the numpy baseline")
    header = (f"{'floor':>15} {'cells':>11} {'range':>6} | {'scan us':>8} {'Mrays/s':>8} | {'fused us':>8} {'Mrays/s':>8}"
              f" | {'unfused us':>10} | {'numpy Mrays/s':>13} {'+belief':>8} | {'x scan':>7} {'x fused':>7}")
    print(header)
    print("-" * len(header))
    for floor in args.floors:
        r = bench_floor(floor, args.poses, args.baseline_poses)
        print(f"{r['floor']:>15} {r['shape'][0]:>5}x{r['shape'][1]:<5} {r['mean_range_cells']:>6.1f} |"
              f" {r['scan_us']:>8.1f} {r['scan_rays_s'] / 1e6:>8.2f} | {r['fused_us']:>8.1f} {r['fused_rays_s'] / 1e6:>8.2f}"
              f" | {r['replay_us']:>10.1f} | {r['base_scan_rays_s'] / 1e6:>13.3f} {r['base_fused_rays_s'] / 1e6:>8.3f}"
              f" | {r['scan_rays_s'] / r['base_scan_rays_s']:>7.0f} {r['fused_rays_s'] / r['base_fused_rays_s']:>7.0f}")
        print(f"{'':>15} wall clock: scan {r['scan_wall_rays_s'] / 1e6:.2f} Mrays/s, fused {r['fused_wall_rays_s'] / 1e6:.2f}"
              f" Mrays/s; coverage observed after the fused run {r['coverage_observed']:.0%}")
    print(f"first call in a fresh process (numba cache present): {first_call_seconds(args.floors[0], cold=False):.2f} s")
    if args.cold:
        print(f"first call in a fresh process, empty numba cache (compile): {first_call_seconds(args.floors[0], cold=True):.2f} s")


if __name__ == "__main__":
    main()
