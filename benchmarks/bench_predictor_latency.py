"""Latency of SenseExpoNet-S (and the U-Net-S baseline) for one 256x256 window on CPU, through several runtimes.

Paths: plain eager, channels-last eager, TorchScript (trace + freeze), torch.compile (inductor
with freezing; skipped with --skip-compile or when it fails) and ONNX Runtime (when the
``onnx``, ``onnxscript`` and ``onnxruntime`` packages are installed). The timed calls are
interleaved (one call of every path per round), so load from other processes affects all
paths alike; the machine's load average is printed before and after. Target (paper Table IV
analogue): SenseExpoNet-S median <= 30 ms on 2 CPU threads through the fastest path.

On a machine shared with other busy processes, torch's OpenMP threads spin-wait at every
barrier and a 2-thread run can become tens of times slower than a 1-thread run; run with
``OMP_WAIT_POLICY=PASSIVE`` there (it must be set before torch is imported). ONNX Runtime is
measured with and without intra-op spinning ("ort-no-spin").

The shipped SenseExpoNet-S is then timed the way the env runs it (``make_predictor("senseexpo-s")``,
whose runtime is ONNX Runtime when installed, see ``senseexpo_gym.predictors.torch_predictor``)
against its torch runtime, interleaved, with the ratio.

    OMP_WAIT_POLICY=PASSIVE python benchmarks/bench_predictor_latency.py [--runs 30] [--threads 2 1] [--skip-compile]
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from senseexpo_gym.predictors.nets import OccupancyNet, SenseExpoNet, SenseExpoNetConfig, UNet, UNetConfig, count_parameters
from senseexpo_gym.predictors.pretrained import pretrained_checkpoint_path
from senseexpo_gym.predictors.registry import make_predictor
from senseexpo_gym.predictors.torch_predictor import TorchPredictor, onnx_cpu_session, export_onnx

WINDOW_CELLS = 256
TARGET_MS = 30.0


def realistic_window(seed: int = 0) -> torch.Tensor:
    """A (1, 3, 256, 256) one-hot window: a free disc with scattered obstacles, uncertain elsewhere."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:WINDOW_CELLS, :WINDOW_CELLS]
    seen = (yy - 128) ** 2 + (xx - 128) ** 2 <= 70**2
    obstacle = seen & (rng.random(seen.shape) < 0.05)
    window = np.stack([seen & ~obstacle, ~seen, obstacle]).astype(np.float32)
    return torch.from_numpy(window)[None]


def build_paths(model: OccupancyNet, x: torch.Tensor, compile_model: bool, onnx_dir: Path) -> dict[str, Callable[[], torch.Tensor | np.ndarray]]:
    """Name -> zero-argument callable running one inference; paths that cannot be built are reported and left out."""
    paths: dict[str, Callable[[], torch.Tensor | np.ndarray]] = {"eager": lambda: model(x)}

    channels_last = type(model)(model.config).eval()
    channels_last.load_state_dict(model.state_dict())
    channels_last = channels_last.to(memory_format=torch.channels_last)
    x_cl = x.contiguous(memory_format=torch.channels_last)
    paths["channels-last"] = lambda: channels_last(x_cl)

    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # TracerWarnings about the shape-dependent branches
        scripted = torch.jit.freeze(torch.jit.trace(model, x))
    paths["torchscript"] = lambda: scripted(x)

    if compile_model:
        try:
            import torch._inductor.config as inductor_config

            inductor_config.freezing = True
            started = time.perf_counter()
            # A private copy: inductor's freezing owns the parameters it folds into constants.
            compiled = torch.compile(copy.deepcopy(channels_last))
            with warnings.catch_warnings(), torch.inference_mode():
                warnings.simplefilter("ignore")
                compiled(x_cl)
            print(f"    torch.compile (inductor, freezing, channels-last) took {time.perf_counter() - started:.1f} s")
            paths["torch.compile"] = lambda: compiled(x_cl)
        except Exception as exc:  # a missing compiler or an inductor bug: report, keep the other paths
            print(f"    torch.compile unavailable: {type(exc).__name__}: {str(exc).splitlines()[0][:120]}")

    try:  # without onnx / onnxruntime (ModuleNotFoundError from the export or the session) the ONNX paths are skipped
        onnx_path = export_onnx(model, onnx_dir / f"{model.arch_name}.onnx", WINDOW_CELLS)
        x_np = x.numpy()
        for name, spinning in (("onnxruntime", True), ("ort-no-spin", False)):
            session = onnx_cpu_session(onnx_path, torch.get_num_threads(), allow_spinning=spinning)  # the env's session options
            paths[name] = lambda session=session: session.run(None, {"windows": x_np})[0]
    except ModuleNotFoundError as exc:
        print(f"    ONNX Runtime path skipped: {exc}")
    return paths


def time_paths(paths: dict[str, Callable[[], object]], runs: int, warmup: int) -> dict[str, list[float]]:
    """Milliseconds per call of every path, interleaved round by round after ``warmup`` untimed rounds."""
    timings: dict[str, list[float]] = {name: [] for name in paths}
    with torch.inference_mode():
        for round_index in range(warmup + runs):
            for name, run in paths.items():
                started = time.perf_counter()
                run()
                elapsed_ms = (time.perf_counter() - started) * 1e3
                if round_index >= warmup:
                    timings[name].append(elapsed_ms)
    return timings


def max_abs_difference(paths: dict[str, Callable[[], object]]) -> dict[str, float]:
    """Largest |output - eager output| per path (ONNX outputs probabilities, so compare on the sigmoid)."""
    with torch.inference_mode():
        reference = torch.sigmoid(paths["eager"]()).numpy()
        differences = {}
        for name, run in paths.items():
            output = run()
            output = output if isinstance(output, np.ndarray) else torch.sigmoid(output).numpy()
            differences[name] = float(np.abs(output - reference).max())
    return differences


def benchmark(threads: int, runs: int, warmup: int, compile_model: bool) -> list[tuple]:
    """Rows (model, path, mean, median, min, max, eager-median ratio, max |dp|) at ``threads`` intra-op threads."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    x = realistic_window()
    models = {
        "SenseExpoNet-S": SenseExpoNet(SenseExpoNetConfig.for_size("S")).eval(),
        "U-Net-S": UNet(UNetConfig.for_size("S")).eval(),
    }
    rows = []
    print(f"{threads} thread(s): load average before {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as onnx_dir:
        for label, model in models.items():
            print(f"  {label}: {count_parameters(model):,} parameters; building paths...")
            paths = build_paths(model, x, compile_model, Path(onnx_dir))
            differences = max_abs_difference(paths)
            timings = time_paths(paths, runs, warmup)
            eager_median = statistics.median(timings["eager"])
            for name, values in timings.items():
                median = statistics.median(values)
                rows.append((label, name, statistics.fmean(values), median, min(values), max(values), eager_median / median, differences[name]))
    env_default = make_predictor("senseexpo-s")  # built after set_num_threads: ONNX Runtime sessions take torch's count
    shipped_torch = TorchPredictor.from_checkpoint(pretrained_checkpoint_path("senseexpo-s"), runtime="torch")
    window = x.numpy()
    shipped = {"torch": lambda: shipped_torch(window), f"env ({env_default.runtime})": lambda: env_default(window)}
    timings = time_paths(shipped, runs, warmup)
    difference = float(np.abs(shipped_torch(window) - env_default(window)).max())
    torch_median = statistics.median(timings["torch"])
    for name, values in timings.items():
        median = statistics.median(values)
        rows.append(("shipped S", name, statistics.fmean(values), median, min(values), max(values), torch_median / median,
                     0.0 if name == "torch" else difference))
    print(f"{threads} thread(s): load average after  {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return rows


def print_table(threads: int, rows: list[tuple]) -> None:
    """The latency table of one thread count, the SenseExpoNet / U-Net ratio and the target verdict."""
    print()
    print(f"--- {threads} thread(s) ---")
    print(f"{'model':<15} {'path':<18} {'mean ms':>8} {'median':>8} {'min':>8} {'max':>8} {'x base':>8} {'max|dp|':>9}")
    for label, name, mean, median, low, high, speedup, difference in rows:
        print(f"{label:<15} {name:<18} {mean:8.2f} {median:8.2f} {low:8.2f} {high:8.2f} {speedup:8.2f} {difference:9.1e}")
    print("x base: the eager median over this path's (the shipped model's: its torch runtime's over this one's)")
    senseexpo = [row for row in rows if row[0] == "SenseExpoNet-S"]
    fastest = min(senseexpo, key=lambda row: row[3])
    env_row = next(row for row in rows if row[0] == "shipped S" and row[1].startswith("env"))
    print(f"shipped SenseExpoNet-S as the env runs it ({env_row[1]}): {env_row[3]:.2f} ms median, {env_row[6]:.2f}x its torch runtime")
    unet_eager = next(row for row in rows if row[0] == "U-Net-S" and row[1] == "eager")
    senseexpo_eager = next(row for row in senseexpo if row[1] == "eager")
    print(f"SenseExpoNet-S eager / U-Net-S eager median: {senseexpo_eager[3] / unet_eager[3]:.2f}")
    verdict = "meets" if fastest[3] <= TARGET_MS else "MISSES"
    print(f"fastest SenseExpoNet-S path: {fastest[1]} at {fastest[3]:.2f} ms median -> {verdict} the {TARGET_MS:.0f} ms target")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30, help="timed calls per path (>= 10)")
    parser.add_argument("--warmup", type=int, default=5, help="untimed warm-up calls per path")
    parser.add_argument("--threads", type=int, nargs="+", default=[2, 1], help="torch / ONNX Runtime intra-op thread counts to measure")
    parser.add_argument("--skip-compile", action="store_true", help="leave out torch.compile (its first call takes tens of seconds)")
    args = parser.parse_args()
    if args.runs < 10:
        parser.error("--runs must be >= 10")
    print(f"batch 1, {WINDOW_CELLS}x{WINDOW_CELLS}, torch {torch.__version__}, {args.runs} runs after {args.warmup} warm-up, {os.cpu_count()} CPUs")
    print(f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '<unset>')} (PASSIVE avoids torch's multi-thread collapse when other processes share the cores)")
    tables = [(threads, benchmark(threads, args.runs, args.warmup, not args.skip_compile)) for threads in args.threads]
    for threads, rows in tables:
        print_table(threads, rows)


if __name__ == "__main__":
    main()
