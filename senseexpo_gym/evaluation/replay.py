"""Episode replays: re-simulate a stored episode from its record and render it as a GIF or an MP4.

A record of schema 3 (:mod:`senseexpo_gym.evaluation.results`) holds the episode's ``setup`` (env id
and overrides, policy name and overrides, seed and start in its key) and the provenance hashes of
the code, env config, policy config and checkpoints it ran with. :func:`replay_job` rebuilds the
job from the setup and refuses, naming the parts, when the installed code or checkpoints are not
the recorded ones (the re-simulation would be another episode); :func:`resimulate` runs it again,
rendering a frame every few steps (:func:`~senseexpo_gym.envs.rendering.render_replay_frame`:
ground truth faint, observed free and walls, the prediction as a colour map, the frontier cells,
the path driven so far, the goal, the robot, a legend and a coverage-vs-T inset), and checks that
the re-simulated trace and trajectory equal the stored ones.

GIF needs nothing beyond the base install (Pillow comes with matplotlib); MP4 needs imageio with its
ffmpeg plugin, the ``replay`` extra (``pip install 'senseexpo_gym[replay]'``).

Command line: ``senseexpo-replay EPISODE.json [--out DIR] [--format gif mp4]`` (:func:`main`);
``senseexpo-bench --replays N`` renders N episodes per policy of a run (:func:`render_replays`).
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from senseexpo_gym.atomic import atomic_write_bytes
from senseexpo_gym.core.frontiers import frontier_mask
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.evaluation.fingerprint import changed_parts
from senseexpo_gym.evaluation.results import TRACE_COLUMNS, EpisodeRecord

REPLAY_EXTRA_HINT = "pip install 'senseexpo_gym[replay]'"
REPLAY_FORMATS = ("gif", "mp4")
#: Trace columns a re-simulation must reproduce exactly (wall-clock is not one of them).
REPRODUCED_COLUMNS = tuple(c for c in TRACE_COLUMNS if c != "step_wall_s")
#: Frames per replay unless told otherwise: the step between frames is chosen to give about this many.
DEFAULT_MAX_FRAMES = 120
#: Longest side of the map part of a frame (pixels); the legend panel comes beside it.
DEFAULT_FRAME_SIDE_PX = 480
DEFAULT_FPS = 12


@dataclass
class Replay:
    """A re-simulated episode: its new record, the frames (RGB uint8) and the step each frame shows."""

    record: EpisodeRecord
    frames: list[np.ndarray]
    frame_steps: list[int]


def load_record(path: str | os.PathLike) -> EpisodeRecord:
    """The episode record in ``path``, or a :class:`ConfigError` naming the file and the problem."""
    try:
        with open(path) as stream:
            data = json.load(stream)
    except OSError as exc:
        raise ConfigError(f"episode file {path}: cannot be read ({exc.strerror or exc})") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(f"episode file {path}: not JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"episode file {path}: expected a JSON object, got {type(data).__name__}")
    return EpisodeRecord.from_json(data, str(path))


def replay_job(record: EpisodeRecord, where: str = "episode"):
    """The :class:`~senseexpo_gym.evaluation.runner.EpisodeJob` that re-simulates ``record``.

    Refuses (:class:`ConfigError`) a record without setup (schema 2), a factory-built policy, a failed episode, and a
    record whose code or checkpoint (or env / policy config) fingerprints differ from what is installed now.
    """
    from senseexpo_gym.evaluation.fingerprint import episode_fingerprint
    from senseexpo_gym.evaluation.runner import EpisodeJob, PolicySpec, job_provenance

    if record.setup is None:
        raise ConfigError(f"{where}: the record has no setup (written before schema 3); rerun the evaluation to record one")
    if record.termination == "error":
        raise ConfigError(f"{where}: the episode failed ({record.error}); there is nothing to replay")
    setup = record.setup
    if setup.get("factory"):
        raise ConfigError(f"{where}: policy {record.key.policy!r} was built by the factory {setup['factory']} (a script's own "
                          "code), which a record cannot rebuild; replays re-simulate registered policies only")
    try:
        policy = setup["policy"]
        spec = PolicySpec(policy["name"], dict(policy["overrides"]), base_policy=policy.get("base_policy"))
        env_id, env_kwargs = setup["env_id"], dict(setup["env_kwargs"])
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"{where}: malformed setup ({exc})") from exc
    parts = job_provenance(env_id, env_kwargs, spec)
    changed = changed_parts(record.provenance, parts)
    if changed:
        raise ConfigError(f"{where}: the installed {' and '.join(changed)} differ from those the episode ran with "
                          f"(recorded {({p: (record.provenance or {}).get(p) for p in changed})}, installed "
                          f"{({p: parts[p] for p in changed})}); a re-simulation would be another episode. Install the "
                          "recorded version, or rerun the evaluation and replay its new records")
    return EpisodeJob(record.key, env_id, env_kwargs, spec, record.max_steps,
                      episode_fingerprint(parts, record.key.start, record.key.seed), None, parts, record.predictors)


def first_difference(stored: EpisodeRecord, replayed: EpisodeRecord) -> str | None:
    """Where the re-simulated episode first differs from the stored one (None when its trace and trajectory are equal)."""
    if replayed.termination != stored.termination:
        return f"termination {replayed.termination!r} instead of {stored.termination!r}"
    for column in REPRODUCED_COLUMNS:
        a, b = stored.trace[column], replayed.trace[column]
        if a != b:
            i = next((k for k, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
            got = b[i] if i < len(b) else "(ended)"
            want = a[i] if i < len(a) else "(ended)"
            return f"trace column {column!r} at index {i}: {got} instead of {want}"
    if stored.trajectory is not None and replayed.trajectory is not None and stored.trajectory != replayed.trajectory:
        for name in ("x_m", "y_m", "heading_rad", "goals"):
            if getattr(stored.trajectory, name) != getattr(replayed.trajectory, name):
                return f"trajectory {name!r} differs"
    return None


def frame_step(steps: int, max_frames: int = DEFAULT_MAX_FRAMES) -> int:
    """Steps between frames so an episode of ``steps`` steps gives at most ``max_frames`` frames (plus its last)."""
    if not (isinstance(max_frames, int) and max_frames >= 1):
        raise ConfigError(f"max_frames = {max_frames!r}: must be an integer >= 1")
    return max(1, math.ceil((steps + 1) / max_frames))


@dataclass(frozen=True)
class ReplaySettings:
    """How replays are rendered: formats, about how many frames, the map's longest side in a frame (px), frames per second."""

    formats: tuple[str, ...] = ("gif",)
    max_frames: int = DEFAULT_MAX_FRAMES
    frame_side_px: int = DEFAULT_FRAME_SIDE_PX
    fps: float = DEFAULT_FPS

    def __post_init__(self) -> None:
        check_replay_formats(self.formats)
        frame_step(1, self.max_frames)  # validates max_frames
        if not (isinstance(self.frame_side_px, int) and self.frame_side_px >= 64):
            raise ConfigError(f"replay frame side {self.frame_side_px!r}: must be an integer >= 64 px")
        if not (isinstance(self.fps, (int, float)) and 0 < self.fps <= 60):
            raise ConfigError(f"replay fps {self.fps!r}: must be in (0, 60]")


class FrameRecorder:
    """A :func:`~senseexpo_gym.evaluation.runner.play_episode` step hook that renders a frame every ``every_steps`` steps
    (:func:`~senseexpo_gym.envs.rendering.render_replay_frame`); :meth:`finish` adds the last step's when it was not one."""

    def __init__(self, title_lines: Sequence[str], max_steps: int, every_steps: int, frame_side_px: int = DEFAULT_FRAME_SIDE_PX) -> None:
        if not (isinstance(every_steps, int) and every_steps >= 1):
            raise ConfigError(f"every_steps = {every_steps!r}: must be an integer >= 1")
        self.title_lines = list(title_lines)
        self.max_steps = max_steps
        self.every_steps = every_steps
        self.frame_side_px = frame_side_px
        self.frames: list[np.ndarray] = []
        self.frame_steps: list[int] = []
        self._trail: list[tuple[float, float]] = []
        self._coverage: list[float] = []
        self._last: tuple[Any, Any, dict[str, Any]] | None = None

    def __call__(self, env: Any, policy: Any, info: dict[str, Any]) -> None:
        view = info["planner_view"]
        self._trail.append(tuple(float(v) for v in env.unwrapped.grid.world_to_cell(view.pose.x_m, view.pose.y_m)))
        self._coverage.append(float(info["coverage"]))
        self._last = (env, policy, info)
        if int(info["step"]) % self.every_steps == 0:
            self._render(env, policy, info)

    def finish(self) -> None:
        """Render the last step seen unless it was rendered already."""
        if self._last is not None and (not self.frame_steps or self.frame_steps[-1] != int(self._last[2]["step"])):
            self._render(*self._last)

    def _render(self, env: Any, policy: Any, info: dict[str, Any]) -> None:
        from senseexpo_gym.envs.rendering import render_episode, render_replay_frame

        view = info["planner_view"]
        goal = policy.goal
        picture = render_episode(env.unwrapped.grid.cells, view.observed, view.predicted, self._trail[-1], view.pose.heading_rad,
                                 view.robot_radius_m / view.resolution_m, goal_rc=goal.cell_rc if goal is not None else None,
                                 trail_rc=np.asarray(self._trail), frontier=frontier_mask(view.observed),
                                 max_side_px=self.frame_side_px)
        self.frames.append(render_replay_frame(picture, self.title_lines, self._coverage, self.max_steps, int(info["step"])))
        self.frame_steps.append(int(info["step"]))


def replay_title(key: Any) -> list[str]:
    """The title lines of an episode's replay: policy, map, start and seed."""
    start = "default" if key.start is None else key.start
    return [key.policy, key.map, f"start {start}, seed {key.seed}"]


def resimulate(record: EpisodeRecord, where: str = "episode", every_steps: int | None = None,
               max_frames: int = DEFAULT_MAX_FRAMES, frame_side_px: int = DEFAULT_FRAME_SIDE_PX, strict: bool = True) -> Replay:
    """Re-simulate ``record`` (see :func:`replay_job`) and render a frame every ``every_steps`` steps (default: about
    ``max_frames`` frames) and at its last step; with ``strict`` a :class:`ConfigError` when the new trace or
    trajectory differs from the stored one (:func:`first_difference`)."""
    from senseexpo_gym.evaluation.runner import play_episode

    job = replay_job(record, where)
    every = every_steps if every_steps is not None else frame_step(record.summary.steps, max_frames)
    recorder = FrameRecorder(replay_title(record.key), record.max_steps, every, frame_side_px)
    replayed = play_episode(job, recorder)
    if replayed.termination == "error":
        raise ConfigError(f"{where}: the re-simulation failed: {replayed.error}")
    recorder.finish()
    difference = first_difference(record, replayed)
    if strict and difference is not None:
        raise ConfigError(f"{where}: the re-simulated episode differs from the stored one ({difference}) although its "
                          "fingerprints match: something it depends on is not deterministic")
    return Replay(replayed, recorder.frames, recorder.frame_steps)


# ---------------------------------------------------------------------- writers
def check_replay_formats(formats: Sequence[str]) -> None:
    """Refuse unknown formats, and MP4 when imageio or its ffmpeg plugin is not installed (before any episode runs)."""
    import importlib.util

    unknown = [f for f in formats if f not in REPLAY_FORMATS]
    if unknown:
        raise ConfigError(f"replay formats {unknown}: known formats are {list(REPLAY_FORMATS)}")
    if "mp4" in formats:
        missing = [m for m in ("imageio", "imageio_ffmpeg") if importlib.util.find_spec(m) is None]
        if missing:
            raise ConfigError(f"MP4 replays need {' and '.join(missing)}, not installed; install them with {REPLAY_EXTRA_HINT}, "
                              "or ask for gif only")


def _even(frames: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Frames padded (white) to one even-sided size: video codecs need it, and GIF frames must share a size."""
    h = max(f.shape[0] for f in frames)
    w = max(f.shape[1] for f in frames)
    h, w = h + h % 2, w + w % 2
    out = []
    for f in frames:
        canvas = np.full((h, w, 3), 255, np.uint8)
        canvas[: f.shape[0], : f.shape[1]] = f
        out.append(canvas)
    return out


def gif_bytes(frames: Sequence[np.ndarray], fps: float = DEFAULT_FPS) -> bytes:
    """An animated GIF of ``frames`` (looping, the last frame held 2 s)."""
    from PIL import Image

    if not frames:
        raise ConfigError("GIF: no frames to write")
    # FASTOCTREE: a fifth of median cut's time at about the same size; the frames hold few colours (map, tint, overlays)
    images = [Image.fromarray(f).quantize(colors=64, method=Image.Quantize.FASTOCTREE) for f in _even(frames)]
    durations = [round(1000 / fps)] * len(images)
    durations[-1] = 2000
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0, optimize=True)
    return buffer.getvalue()


def mp4_bytes(frames: Sequence[np.ndarray], fps: float = DEFAULT_FPS) -> bytes:
    """An H.264 MP4 of ``frames`` through imageio's ffmpeg plugin (the ``replay`` extra)."""
    check_replay_formats(["mp4"])
    import imageio.v2 as imageio

    if not frames:
        raise ConfigError("MP4: no frames to write")
    with tempfile.TemporaryDirectory(prefix="senseexpo-replay-") as folder:  # ffmpeg writes to a file, not a stream
        temp = os.path.join(folder, "replay.mp4")
        with imageio.get_writer(temp, format="FFMPEG", mode="I", fps=fps, codec="libx264", pixelformat="yuv420p",
                                macro_block_size=2, ffmpeg_log_level="error") as writer:
            for frame in _even(frames):
                writer.append_data(frame)
        with open(temp, "rb") as stream:
            return stream.read()


#: Encoder of each replay format.
ENCODERS = {"gif": gif_bytes, "mp4": mp4_bytes}


def encode_media(frames: Sequence[np.ndarray], formats: Sequence[str], fps: float = DEFAULT_FPS) -> dict[str, bytes]:
    """{format: file content} of ``frames`` in each of ``formats``."""
    check_replay_formats(formats)
    return {f: ENCODERS[f](frames, fps) for f in formats}


def write_media(media: dict[str, bytes], out_dir: str | os.PathLike, episode_id: str) -> list[Path]:
    """Each encoded replay at its :func:`replay_paths` place, written atomically; returns the paths."""
    return [atomic_write_bytes(path, data) for path, data in zip(replay_paths(out_dir, episode_id, list(media)), media.values())]


def write_replay(replay: Replay, out_dir: str | os.PathLike, formats: Sequence[str] = ("gif",), fps: float = DEFAULT_FPS) -> list[Path]:
    """``<out_dir>/<episode_id>.<format>`` for each format; returns the paths."""
    return write_media(encode_media(replay.frames, formats, fps), out_dir, replay.record.key.episode_id)


def replay_paths(out_dir: str | os.PathLike, episode_id: str, formats: Sequence[str]) -> list[Path]:
    """Where the replays of an episode are (or go) under ``out_dir``."""
    return [Path(out_dir) / f"{episode_id}.{fmt}" for fmt in formats]


def chosen_for_replay(episodes: Sequence[EpisodeRecord], per_policy: int) -> list[EpisodeRecord]:
    """The first ``per_policy`` episodes of each policy (in episode order) that can be replayed (not failed, not
    factory-built)."""
    if not (isinstance(per_policy, int) and per_policy >= 0):
        raise ConfigError(f"replays per policy = {per_policy!r}: must be an integer >= 0")
    chosen: dict[str, list[EpisodeRecord]] = {}
    for record in episodes:
        if record.termination != "error" and record.setup is not None and not record.setup.get("factory"):
            picked = chosen.setdefault(record.key.policy, [])
            if len(picked) < per_policy:
                picked.append(record)
    return [r for picked in chosen.values() for r in picked]


def render_replays(episodes: Sequence[EpisodeRecord], out_dir: str | os.PathLike, per_policy: int,
                   formats: Sequence[str] = ("gif",), progress: bool = True) -> dict[str, list[Path]]:
    """The replays of :func:`chosen_for_replay` under ``out_dir``: the files the run rendered as it went (the
    evaluation loop's ``replays``) where they exist, a re-simulation (:func:`resimulate`) for the others (e.g. episodes
    a resumed run loaded). Returns {episode id: paths}; an episode that cannot be re-simulated (its record names other
    code or checkpoints than those installed) is left out with one line on stderr."""
    from tqdm import tqdm

    check_replay_formats(formats)
    chosen = chosen_for_replay(episodes, per_policy)
    written: dict[str, list[Path]] = {}
    todo = []
    for record in chosen:
        paths = replay_paths(out_dir, record.key.episode_id, formats)
        if all(p.is_file() for p in paths):
            written[record.key.episode_id] = paths
        else:
            todo.append(record)
    for record in tqdm(todo, desc="replays", unit="ep", disable=not progress or not todo):
        try:
            replay = resimulate(record, where=f"episode {record.key.episode_id}")
        except ConfigError as exc:  # e.g. the code changed since the run: the results stand, this replay is left out
            print(f"replay skipped: {exc}", file=sys.stderr)
            continue
        written[record.key.episode_id] = write_replay(replay, out_dir, formats)
    return {r.key.episode_id: written[r.key.episode_id] for r in chosen if r.key.episode_id in written}


# ---------------------------------------------------------------------- command line
def main(argv: list[str] | None = None) -> int:
    """``senseexpo-replay``: render stored episodes as GIF / MP4 (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="senseexpo-replay", description="Re-simulate stored episodes and render them as GIF / MP4.")
    parser.add_argument("episodes", nargs="+", help="episode files (<run>/episodes/*.json)")
    parser.add_argument("--out", default=None, help="folder for the replays (default: <run>/replays beside each file)")
    parser.add_argument("--format", nargs="+", default=["gif"], choices=REPLAY_FORMATS, dest="formats")
    parser.add_argument("--max-frames", type=int, default=DEFAULT_MAX_FRAMES, help="about this many frames per replay")
    parser.add_argument("--every", type=int, default=None, help="steps between frames (overrides --max-frames)")
    parser.add_argument("--fps", type=float, default=DEFAULT_FPS)
    parser.add_argument("--side", type=int, default=DEFAULT_FRAME_SIDE_PX, help="longest side of the map in a frame (px)")
    args = parser.parse_args(argv)
    try:
        for name in args.episodes:
            path = Path(name)
            record = load_record(path)
            replay = resimulate(record, str(path), args.every, args.max_frames, args.side)
            out = Path(args.out) if args.out else path.parent.parent / "replays"
            for written in write_replay(replay, out, args.formats, args.fps):
                print(f"{written} ({len(replay.frames)} frames)")
    except ConfigError as exc:
        print(f"senseexpo-replay: {exc}", file=sys.stderr)
        return 2
    return 0


__all__ = [
    "REPLAY_FORMATS", "Replay", "ReplaySettings", "FrameRecorder", "check_replay_formats", "load_record", "replay_job",
    "first_difference", "frame_step", "replay_title", "resimulate", "gif_bytes", "mp4_bytes", "encode_media", "write_media",
    "write_replay", "replay_paths", "chosen_for_replay", "render_replays", "main",
]
