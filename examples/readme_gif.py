"""Regenerate the README's picture: a replay of the default SenseExpo planner exploring a procedural house.

    .venv/bin/python examples/readme_gif.py [--out docs/images/senseexpo_house.gif]

One episode of ``senseexpo_frontier`` with the env's default predictor (the shipped SenseExpoNet-S) on the
embedded procedural house 0, seed 0, rendered as it runs (``senseexpo_gym.evaluation.replay``) and written
atomically; refuses to write a file of 2 MB or more (the README shows it inline).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from senseexpo_gym.atomic import atomic_write_bytes
from senseexpo_gym.evaluation import EvaluationConfig, evaluate, procedural_maps
from senseexpo_gym.evaluation.replay import ReplaySettings

MAX_BYTES = 2_000_000


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="docs/images/senseexpo_house.gif")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="readme-gif-") as folder:
        # a frame every 4 steps (the house takes about 190), 400 px maps, 10 frames per second
        config = EvaluationConfig(max_steps=400, out_dir=folder, progress=False, replays=1,
                                  replay_settings=ReplaySettings(("gif",), max_frames=100, frame_side_px=400, fps=10))
        result = evaluate(["senseexpo_frontier"], procedural_maps(1, "house"), starts=[None], seeds=[0], config=config)
        episode = result.episodes[0]
        data = (Path(folder) / "replays" / f"{episode.key.episode_id}.gif").read_bytes()
    if len(data) >= MAX_BYTES:
        print(f"readme_gif: the GIF is {len(data) / 1e6:.2f} MB, over the README's 2 MB: fewer frames or a smaller side", file=sys.stderr)
        return 1
    path = atomic_write_bytes(args.out, data)
    print(f"{path}: {len(data) / 1e6:.2f} MB, {episode.summary.steps} steps, {episode.termination}, "
          f"final coverage {episode.summary.final_coverage:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
