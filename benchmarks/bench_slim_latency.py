"""Latency of the slimmer SenseExpoNet-S decoders against the full S, through ONNX Runtime (the env's runtime path).

Each network is exported to ONNX and timed in its own block of calls (batch 1, one 256 x 256 window), not interleaved
with the others: ONNX Runtime's intra-op threads spin between calls, and interleaving sessions makes them fight for
the cores (the interleaved figures of ``reproduce.py table4`` are higher for that reason). The target of the faster S:
<= 15 ms per window on 2 threads. Weights do not change the time, so untrained networks are timed unless
``--checkpoint`` names a trained slim one.

    OMP_WAIT_POLICY=PASSIVE python benchmarks/bench_slim_latency.py [--threads 2] [--runs 50] [--fractions 1 0.5 0.25]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

from bench_predictor_latency import realistic_window  # noqa: E402
from senseexpo_gym.predictors.checkpoint import load_checkpoint  # noqa: E402
from senseexpo_gym.predictors.nets import SenseExpoNet, SenseExpoNetConfig, count_parameters  # noqa: E402
from senseexpo_gym.predictors.torch_predictor import onnx_cpu_session, export_onnx  # noqa: E402

TARGET_MS = 15.0


def time_session(path: Path, window: object, threads: int, runs: int, warmup: int = 5) -> list[float]:
    """Milliseconds per call of one ONNX Runtime session (the env's options, intra-op spinning on), ``runs`` calls after
    ``warmup``."""
    session = onnx_cpu_session(path, threads, allow_spinning=True)
    times = []
    for i in range(warmup + runs):
        started = time.perf_counter()
        session.run(None, {"windows": window})
        if i >= warmup:
            times.append((time.perf_counter() - started) * 1e3)
    return times


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--fractions", type=float, nargs="+", default=[1.0, 0.5, 0.375, 0.25], help="decoder width fractions (1 = full S)")
    parser.add_argument("--checkpoint", action="append", default=[], help="also time this trained checkpoint")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    window = realistic_window().numpy()
    models = {f"decoder x{fraction:g}": SenseExpoNet(SenseExpoNetConfig.for_size("S", decoder_width_fraction=fraction)).eval()
              for fraction in args.fractions}
    models.update({Path(path).name: load_checkpoint(path)[0].eval() for path in args.checkpoint})
    print(f"ONNX Runtime, {args.threads} thread(s), batch 1, 256 x 256, {args.runs} runs each; load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for label, model in models.items():
            path = export_onnx(model, Path(folder) / f"{len(rows)}.onnx", 256)
            times = time_session(path, window, args.threads, args.runs)
            rows.append((label, count_parameters(model), statistics.median(times), min(times)))
    base = rows[0][2]
    print(f"{'network':<24} {'params':>9} {'median ms':>10} {'min ms':>8} {'x ' + rows[0][0]:>16}")
    for label, params, median, low in rows:
        verdict = "meets" if median <= TARGET_MS else "misses"
        print(f"{label:<24} {params:>9,} {median:>10.2f} {low:>8.2f} {median / base:>16.2f}  ({verdict} {TARGET_MS:.0f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
