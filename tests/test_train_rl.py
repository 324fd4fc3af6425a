"""``senseexpo-train-rl`` and ``rl:PATH``: a 512-step MaskablePPO run trains, saves, resumes, loads and runs in the benchmark."""

from __future__ import annotations

import csv
import json
import zipfile

import numpy as np
import pytest

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.evaluation.learned import policy_spec
from senseexpo_gym.research.train_rl import checkpoints, main as train_main

#: A tiny, fast run: procedural houses, 64-cell windows, the smoothing predictor, two envs in this process.
FAST = ["--maps", "procedural:house", "--envs", "2", "--vec", "dummy", "--predictor", "smoothing", "--n-steps", "64",
        "--batch-size", "64", "--n-epochs", "1", "--max-steps", "150", "--macro-step-budget", "20", "--reward-scale", "0.02", "--no-progress"]


@pytest.fixture(autouse=True)
def _data_env(data_root, monkeypatch):
    monkeypatch.setenv("SENSEEXPO_DATA", str(data_root))


def progress_rows(out) -> list[dict]:
    with open(out / "logs" / "progress.csv", newline="") as stream:
        return list(csv.DictReader(stream))


def test_maskable_ppo_trains_saves_resumes_loads_and_runs_in_the_benchmark(tmp_path, capsys):
    from senseexpo_gym.evaluation.cli import main as bench_main
    from senseexpo_gym.rl.sb3_policy import load_model, model_metadata, policy_from_model

    out = tmp_path / "run"
    assert train_main(["--out", str(out), "--timesteps", "256", "--checkpoint-every", "128", "--seed", "1", *FAST]) == 0
    assert [steps for steps, _ in checkpoints(out)] == [128, 256]
    assert train_main(["--out", str(out), "--timesteps", "256", "--seed", "1", *FAST]) == 2  # a second run must say --resume
    assert "pass --resume" in capsys.readouterr().err
    assert train_main(["--out", str(out), "--timesteps", "512", "--seed", "2", "--resume", *FAST]) == 2  # other settings: refused
    assert "seed: 1 -> 2" in capsys.readouterr().err

    assert train_main(["--out", str(out), "--timesteps", "512", "--checkpoint-every", "128", "--seed", "1", "--resume", *FAST]) == 0
    assert "512 timesteps" in capsys.readouterr().out
    assert [steps for steps, _ in checkpoints(out)] == [256, 384, 512]  # the newest three kept
    rows = progress_rows(out)
    assert [int(r["time/total_timesteps"]) for r in rows] == [128, 256, 384, 512]  # the resumed run continued the count and the log
    assert all(0 < float(r["rollout/ep_coverage_mean"]) <= 1 for r in rows if r["rollout/ep_coverage_mean"])
    assert (out / "logs" / "learning_curve.png").stat().st_size > 1000

    model = load_model(out / "model.zip")
    assert model.num_timesteps == 512 and type(model).__name__ == "MaskablePPO"
    meta = model_metadata(model)
    assert meta["num_candidates"] == 16 and meta["macro_step_budget"] == 20 and meta["window_cells"] == 64
    policy = policy_from_model(model)
    assert policy.config.macro_step_budget == 20
    assert meta["policy_net"] == "scorer" and type(model.policy).__name__ == "CandidateScorerPolicy" and meta["reward_scale"] == 0.02

    # The exported scorer (learned_frontier's weights file) chooses exactly as the model zip does.
    import gymnasium as gym

    from senseexpo_gym.policies import make_policy
    from senseexpo_gym.policies.candidates import CANDIDATES_KEY, MASK_KEY
    from senseexpo_gym.rl.sb3_policy import ModelChooser

    learned = make_policy("learned_frontier", weights=str(out / "scorer.pt"), macro_step_budget=20)
    assert learned.metadata["timesteps"] == 512 and learned.metadata["maps"] == "procedural:house"
    env = gym.make("SenseExpo-FrontierChoice-House-v0", window_cells=64, overview_cells=64, predictor="smoothing", macro_step_budget=20)
    observation, info = env.reset(seed=5)
    model_chooser = ModelChooser(model)
    for _ in range(4):
        candidates = env.unwrapped.candidates
        plain = {k: v for k, v in observation.items() if k not in (CANDIDATES_KEY, MASK_KEY)}
        slot = learned.chooser(candidates, None, info["planner_view"])
        assert slot == model_chooser(candidates, plain, info["planner_view"]) and candidates.mask[slot]
        observation, _, terminated, truncated, info = env.step(slot)
        if terminated or truncated:
            break
    env.close()

    bench = tmp_path / "bench"
    status = bench_main(["--maps", "procedural:house:1", "--policies", "nearest_frontier", f"rl:{out / 'model.zip'}", "--predictor", "smoothing",
                         "--max-steps", "120", "--out", str(bench), "--no-progress"])
    assert status == 0, capsys.readouterr().err
    summaries = list(csv.DictReader(open(bench / "summaries.csv", newline="")))
    learned = [r for r in summaries if r["policy"].startswith("rl:")]
    assert len(learned) == 1 and learned[0]["termination"] != "error"
    episode = json.loads(next((bench / "episodes").glob("rl_*.json")).read_text())
    assert episode["trace"]["T"] == list(range(len(episode["trace"]["T"])))  # one trace row per time step T
    assert episode["trace"]["coverage"][-1] > episode["trace"]["coverage"][0]
    run = json.loads((bench / "run.json").read_text())
    assert run["policies"][f"rl:{out / 'model.zip'}"]["model_sha256"] == learned_sha(out / "model.zip")
    assert any(p.suffix == ".png" for p in bench.rglob("*.png"))


def learned_sha(path) -> str:
    from senseexpo_gym.rl.sb3_policy import model_sha256

    return model_sha256(path)


def test_ppo_baseline_on_the_continuous_goal_env_trains_and_evaluates(tmp_path):
    from senseexpo_gym.evaluation.runner import EvaluationConfig, evaluate, procedural_maps

    out = tmp_path / "ppo"
    fast = [a for a in FAST if a not in ("--macro-step-budget", "20")]
    fast[fast.index("--envs") + 1] = "1"
    assert train_main(["--out", str(out), "--algo", "ppo", "--timesteps", "64", *fast]) == 0
    spec = policy_spec(f"rl:{out / 'model.zip'}")
    result = evaluate([spec], procedural_maps(1, "house"), "published", [0],
                      EvaluationConfig(env_id="SenseExpo-House-v0", env_overrides={"predictor": "smoothing"}, max_steps=25, progress=False))
    (episode,) = result.episodes
    assert episode.termination == "max_steps" and episode.error is None and len(episode.trace["T"]) == 26


def test_the_mlp_policy_net_trains_on_the_whole_observation_and_writes_no_scorer(tmp_path, capsys):
    """--policy-net mlp: SB3's MultiInputPolicy over windows, overview and candidates; rl:PATH runs it, no scorer.pt."""
    from senseexpo_gym.rl.sb3_policy import load_model, policy_from_model

    out = tmp_path / "mlp"
    fast = list(FAST)
    fast[fast.index("--envs") + 1] = "1"
    assert train_main(["--out", str(out), "--policy-net", "mlp", "--timesteps", "64", *fast]) == 0
    model = load_model(out / "model.zip")
    assert type(model.policy).__name__ == "MaskableMultiInputActorCriticPolicy" and not (out / "scorer.pt").exists()
    assert policy_from_model(model).config.num_candidates == 16

    # A run folder from before --policy-net (no such key in train_rl.json) was an mlp run: resuming it as scorer is refused.
    settings = json.loads((out / "train_rl.json").read_text())
    del settings["policy_net"], settings["reward_scale"]
    (out / "train_rl.json").write_text(json.dumps(settings))
    assert train_main(["--out", str(out), "--timesteps", "128", "--resume", *FAST]) == 2
    assert "policy_net: 'mlp' -> 'scorer'" in capsys.readouterr().err
    assert train_main(["--out", str(out), "--policy-net", "mlp", "--reward-scale", "1", "--timesteps", "64", "--resume",
                       *[a for a in fast if a not in ("--reward-scale", "0.02")]]) == 0


def test_a_missing_or_corrupt_model_is_refused_naming_it(tmp_path, capsys):
    from senseexpo_gym.evaluation.cli import main as bench_main

    with pytest.raises(ConfigError, match="rl model /no/such/model.zip: no such file"):
        policy_spec("rl:/no/such/model.zip")
    corrupt = tmp_path / "model.zip"
    corrupt.write_text("not a zip")
    with pytest.raises(ConfigError, match=f"rl model {corrupt} is not a stable-baselines3 model zip"):
        policy_spec(f"rl:{corrupt}")
    foreign = tmp_path / "foreign.zip"
    with zipfile.ZipFile(foreign, "w") as archive:
        archive.writestr("data", json.dumps({"policy_class": {}}))
    with pytest.raises(ConfigError, match=f"rl model {foreign} cannot be loaded as PPO"):
        policy_spec(f"rl:{foreign}")
    with pytest.raises(ConfigError, match="give the model file after 'rl:'"):
        policy_spec("rl:")
    assert bench_main(["--maps", "procedural:house:1", "--policies", f"rl:{corrupt}", "--out", str(tmp_path / "b"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"rl model {corrupt}" in err[0]


def test_fit_observation_crops_pads_and_resizes_to_the_model_space():
    from gymnasium import spaces

    from senseexpo_gym.rl.sb3_policy import fit_observation

    observed = np.zeros((3, 8, 8), np.uint8)
    observed[0] = np.arange(64, dtype=np.uint8).reshape(8, 8)
    space = spaces.Dict({"observed": spaces.Box(0, 255, (3, 4, 4), np.uint8), "overview": spaces.Box(0, 255, (3, 2, 2), np.uint8),
                         "pose": spaces.Box(-1, 1, (4,), np.float32)})
    obs = {"observed": observed, "overview": np.full((3, 4, 4), 7, np.uint8), "pose": np.zeros(4, np.float32)}
    fitted = fit_observation(obs, space)
    np.testing.assert_array_equal(fitted["observed"][0], observed[0, 2:6, 2:6])  # the centre cell (4, 4) stays at the centre (2, 2)
    assert fitted["overview"].shape == (3, 2, 2) and np.all(fitted["overview"] == 7)
    bigger = spaces.Dict({"observed": spaces.Box(0, 255, (3, 12, 12), np.uint8)})
    padded = fit_observation(obs, bigger)["observed"]
    np.testing.assert_array_equal(padded[0, 2:10, 2:10], observed[0])
    assert np.all(padded[1, 0, :] == 255) and np.all(padded[0, 0, :] == 0)  # outside the window: uncertain
    with pytest.raises(ConfigError, match="the model expects observation 'predicted'"):
        fit_observation(obs, spaces.Dict({"predicted": spaces.Box(0, 255, (1, 4, 4), np.uint8)}))
