"""Trajectories in episode records, and replays re-simulated from them (senseexpo_gym.evaluation.replay)."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.evaluation import EvaluationConfig, MapSpec, PolicySpec, evaluate
from senseexpo_gym.evaluation.replay import (
    first_difference, frame_step, load_record, main as replay_main, render_replays, replay_job, resimulate, write_replay,
)
from senseexpo_gym.evaluation.results import EpisodeRecord
from senseexpo_gym.loaders.collections import kth_xml_training_floors

FLOOR = "0510030941_A_40_1_105"  # a KTH XML training floor
MAX_STEPS = 60
POLICIES = ("nearest_frontier", "senseexpo_frontier")


def _factory_policy(env):  # top level: a factory-built policy, which a record cannot rebuild
    from senseexpo_gym.policies import make_policy

    return make_policy("nearest_frontier")


@pytest.fixture(scope="module")
def run(tmp_path_factory, data_root):
    """Both policies and a factory-built one on a real training floor (random start), the env's default predictor."""
    floor = next(p for p in kth_xml_training_floors(str(data_root)) if p.stem == FLOOR)
    out = tmp_path_factory.mktemp("replay-run")
    maps = [MapSpec(FLOOR, "kth-xml-train", {"map_source": "file", "map_path": str(floor), "start_mode": "random"})]
    result = evaluate([*POLICIES, PolicySpec("factory_nf", factory=_factory_policy)], maps, starts=[None], seeds=[3],
                      config=EvaluationConfig(max_steps=MAX_STEPS, out_dir=str(out), progress=False))
    return out, {e.key.policy: e for e in result.episodes}


def _file(out, record):
    return out / "episodes" / f"{record.key.episode_id}.json"


@pytest.mark.parametrize("policy", POLICIES)
def test_record_holds_a_trajectory_that_follows_the_trace(run, policy):
    out, records = run
    record = load_record(_file(out, records[policy]))
    trajectory = record.trajectory
    steps = len(record.trace["T"])
    assert steps == MAX_STEPS + 1 and record.termination == "max_steps"
    assert len(trajectory.x_m) == len(trajectory.y_m) == len(trajectory.heading_rad) == steps
    # the path it drove: consecutive poses no farther apart than the robot moves in one step, and their sum is the distance
    xy = np.stack([trajectory.x_m, trajectory.y_m], axis=1)
    hops = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert hops.max() < 1.0 and hops.sum() > 1.0
    assert math.isclose(hops.sum(), record.trace["path_length_m"][-1], rel_tol=0.05, abs_tol=0.05)
    # goals: the first chosen on the first step, steps increasing, cells on the map, a source named
    goals = trajectory.goals
    assert goals and goals[0][0] == 0
    assert [g[0] for g in goals] == sorted(g[0] for g in goals)
    assert all(r >= 0 and c >= 0 and isinstance(s, str) and s for _, r, c, s in goals)
    assert trajectory.goal_at(goals[-1][0]) == goals[-1] and trajectory.goal_at(-1) is None
    assert record.setup["policy"]["name"] == policy and record.setup["factory"] is None
    assert record.setup["env_kwargs"]["max_steps"] == MAX_STEPS


def test_schema_2_records_still_load_but_cannot_be_replayed(run):
    out, records = run
    data = json.loads(_file(out, records["nearest_frontier"]).read_text())
    data["schema_version"] = 2
    del data["trajectory"], data["setup"]
    old = EpisodeRecord.from_json(data)
    assert old.trajectory is None and old.setup is None
    assert old.summary == records["nearest_frontier"].summary
    with pytest.raises(ConfigError, match="no setup"):
        replay_job(old)


@pytest.mark.parametrize("policy", POLICIES)
def test_resimulation_reproduces_the_stored_episode_and_renders_frames(run, policy):
    out, records = run
    record = load_record(_file(out, records[policy]))
    replay = resimulate(record, max_frames=10)
    assert first_difference(record, replay.record) is None
    assert replay.record.trajectory == record.trajectory
    every = frame_step(MAX_STEPS, 10)
    assert replay.frame_steps == [*range(0, MAX_STEPS + 1, every)] + ([MAX_STEPS] if MAX_STEPS % every else [])
    shapes = {f.shape for f in replay.frames}
    assert len(shapes) == 1 and next(iter(shapes))[2] == 3
    first, last = replay.frames[0], replay.frames[-1]
    assert first.dtype == np.uint8 and not np.array_equal(first, last)  # the map filled in and the robot moved


def test_replay_refuses_other_code_or_checkpoints_and_factory_policies(run):
    out, records = run
    record = load_record(_file(out, records["senseexpo_frontier"]))
    for part in ("code", "checkpoints"):
        tampered = copy.deepcopy(record)
        tampered.provenance[part] = "0" * 16
        with pytest.raises(ConfigError, match=f"installed {part} differ"):
            replay_job(tampered)
    with pytest.raises(ConfigError, match="factory"):
        replay_job(load_record(_file(out, records["factory_nf"])))


def test_resimulation_that_differs_from_the_record_is_reported(run):
    out, records = run
    record = load_record(_file(out, records["nearest_frontier"]))
    record.trace["coverage"][20] += 0.01
    with pytest.raises(ConfigError, match="trace column 'coverage' at index 20"):
        resimulate(record, max_frames=2)
    assert "coverage" in first_difference(record, resimulate(record, max_frames=2, strict=False).record)


def test_gif_and_mp4_hold_every_frame(run, tmp_path):
    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    from PIL import Image

    out, records = run
    replay = resimulate(load_record(_file(out, records["nearest_frontier"])), max_frames=8)
    gif, mp4 = write_replay(replay, tmp_path, ["gif", "mp4"], fps=5)
    with Image.open(gif) as image:
        assert image.n_frames == len(replay.frames)
        h, w = replay.frames[0].shape[:2]
        assert image.size == (w + w % 2, h + h % 2)
    reader = imageio.get_reader(mp4)
    try:
        assert reader.count_frames() == len(replay.frames)
    finally:
        reader.close()
    with pytest.raises(ConfigError, match="known formats"):
        write_replay(replay, tmp_path, ["webm"])


def test_render_replays_takes_per_policy_replayable_episodes(run, tmp_path):
    out, records = run
    written = render_replays(list(records.values()), tmp_path, per_policy=1, progress=False)
    assert sorted(written) == sorted(records[p].key.episode_id for p in POLICIES)  # the factory-built one is skipped
    assert all(path.is_file() and path.suffix == ".gif" for paths in written.values() for path in paths)


def test_replay_command_writes_beside_the_run_and_names_bad_files(run, tmp_path, capsys):
    out, records = run
    assert replay_main([str(_file(out, records["nearest_frontier"])), "--out", str(tmp_path), "--max-frames", "3"]) == 0
    assert (tmp_path / f"{records['nearest_frontier'].key.episode_id}.gif").is_file()
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert replay_main([str(bad)]) == 2
    assert "bad.json: not JSON" in capsys.readouterr().err


def test_bench_renders_replays_and_refuses_a_bad_count(tmp_path, capsys):
    from senseexpo_gym.evaluation.cli import main as bench_main

    out = tmp_path / "bench"
    args = ["--maps", "procedural:house:1", "--policies", "nearest_frontier", "--max-steps", "30", "--predictor", "smoothing",
            "--out", str(out), "--no-progress"]
    assert bench_main([*args, "--replays", "1"]) == 0
    gifs = sorted((out / "replays").glob("*.gif"))
    assert [g.name for g in gifs] == ["nearest_frontier__procedural-house-house-0__start-0__seed-0.gif"]
    assert "replay: " in capsys.readouterr().out
    assert bench_main([*args, "--replays", "-1"]) == 2
    assert "--replays -1" in capsys.readouterr().err


def test_replays_render_while_the_episodes_run_and_resimulate_when_loaded(tmp_path):
    """EvaluationConfig.replays: the first episode of each policy renders its replay in the worker; a resumed run loads the
    episodes, keeps the replay files it finds and re-simulates the missing one."""
    from senseexpo_gym.evaluation import procedural_maps
    from senseexpo_gym.evaluation.replay import ReplaySettings

    config = EvaluationConfig(env_overrides={"predictor": "smoothing"}, max_steps=30, out_dir=str(tmp_path), progress=False,
                              replays=1, replay_settings=ReplaySettings(("gif",), max_frames=5))
    result = evaluate(["nearest_frontier"], procedural_maps(2, "house"), starts=[None], seeds=[0], config=config)
    first = result.episodes[0].key.episode_id
    assert sorted(p.name for p in (tmp_path / "replays").iterdir()) == [f"{first}.gif"]  # the first episode only
    again = evaluate(["nearest_frontier"], procedural_maps(2, "house"), starts=[None], seeds=[0], config=config)
    assert again.resume.reused == 2 and again.episodes[0].media is None
    gif = tmp_path / "replays" / f"{first}.gif"
    stamp = gif.stat().st_mtime_ns
    assert render_replays(again.episodes, tmp_path / "replays", 1, progress=False) == {first: [gif]}
    assert gif.stat().st_mtime_ns == stamp  # found, not rendered again
    gif.unlink()
    assert render_replays(again.episodes, tmp_path / "replays", 1, progress=False) == {first: [gif]} and gif.is_file()
    with pytest.raises(ConfigError, match="replays = -1"):
        EvaluationConfig(replays=-1)


def test_readme_gif_is_regenerated_under_2_mb(tmp_path):
    """examples/readme_gif.py, the README's documented command for its picture."""
    import importlib.util
    from pathlib import Path

    from PIL import Image

    script = Path(__file__).resolve().parents[1] / "examples" / "readme_gif.py"
    spec = importlib.util.spec_from_file_location("readme_gif", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "house.gif"
    assert module.main(["--out", str(out)]) == 0
    assert 0 < out.stat().st_size < module.MAX_BYTES
    with Image.open(out) as image:
        assert image.n_frames >= 20


def test_render_replays_leaves_out_what_cannot_be_resimulated(run, tmp_path, capsys):
    out, records = run
    stale = copy.deepcopy(records["nearest_frontier"])
    stale.provenance["code"] = "0" * 16  # a record of other code: the run's results stand, its replay is left out
    written = render_replays([stale, records["senseexpo_frontier"]], tmp_path, per_policy=1, progress=False)
    assert list(written) == [records["senseexpo_frontier"].key.episode_id]
    err = capsys.readouterr().err
    assert "replay skipped" in err and "installed code differ" in err
