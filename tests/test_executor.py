"""The evaluation's executors: local processes (1 and 2 workers) and Ray give the same episodes, files and resume.

One small real benchmark (nearest frontier and SenseExpo frontier on a procedural flat and a
small KTH floor, 2 seeds, 60 steps, the non-learned smoothing predictor) runs on each backend;
Ray is started once for the module on 2 CPUs. Also: a policy factory raising inside a Ray worker
fails its own episodes only, sweep grids expand into labelled policies, and the CLI refuses a bad
``--backend`` / ``--address`` / ``--sweep`` with one line and exit status 2.
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.evaluation import EvaluationConfig, EvaluationResult, MapSpec, PolicySpec, evaluate, procedural_maps
from senseexpo_gym.evaluation.cli import main as bench_main
from senseexpo_gym.evaluation.executor import LocalProcessExecutor, RayExecutor, check_backend, make_executor, threads_per_worker
from senseexpo_gym.evaluation.results import TRACE_COLUMNS
from senseexpo_gym.evaluation.sweep import expand_grid, load_sweep, parse_sweep

POLICIES = ["nearest_frontier", "senseexpo_frontier"]
SEEDS = [0, 1]
MAX_STEPS = 60
SMALL_KTH_FLOOR = "50052751"  # 256 x 786 cells, no published starts (one env-default start)
WALL_CLOCK_FIELDS = ("wall_s", "mean_step_wall_s")


def benchmark_maps(data_root: Path) -> list[MapSpec]:
    """A procedural flat and one small KTH test floor."""
    kth = MapSpec(SMALL_KTH_FLOOR, "kth", {"map_source": "file", "map_path": str(data_root / "kth" / "grids" / SMALL_KTH_FLOOR)})
    return procedural_maps(1, "flat") + [kth]


def bench_config(out_dir: Path, **where) -> EvaluationConfig:
    return EvaluationConfig(max_steps=MAX_STEPS, progress=False, out_dir=str(out_dir), env_overrides={"predictor": "smoothing"}, **where)


def comparable(result: EvaluationResult) -> list:
    """Every episode's key, termination, error, trace and summary, without wall-clock times, in episode order."""
    rows = []
    for e in sorted(result.episodes, key=lambda e: e.key.episode_id):
        trace = {c: e.trace[c] for c in TRACE_COLUMNS if c != "step_wall_s"}
        summary = {k: v for k, v in dataclasses.asdict(e.summary).items() if k not in WALL_CLOCK_FIELDS}
        rows.append((e.key, e.termination, e.error, trace, summary))
    return rows


def stored_identities(out_dir: Path) -> dict[str, tuple]:
    """``{episode file name: (key, fingerprint, provenance)}`` of every episode file under ``out_dir``."""
    identities = {}
    for path in sorted((out_dir / "episodes").glob("*.json")):
        data = json.loads(path.read_text())
        identities[path.name] = (data["key"], data["fingerprint"], data["provenance"])
    return identities


def exploding_policy_factory(env):
    """A policy factory that fails in the worker, before the episode's first step."""
    raise RuntimeError("factory exploded in the worker")


def thread_report_factory(env):
    """A policy factory that fails with the worker's torch and OpenMP thread counts as its message."""
    import os

    import torch

    raise RuntimeError(f"threads torch={torch.get_num_threads()} omp={os.environ.get('OMP_NUM_THREADS')}")


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance (2 CPUs) for the module; the runs' Ray executors use it and leave it running."""
    ray = pytest.importorskip("ray")
    # Ray workers cannot import this test module (pytest put its folder on sys.path here only): ship its functions by value.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    started = time.perf_counter()
    with RayExecutor(workers=2) as executor:
        print(f"Ray started in {time.perf_counter() - started:.1f} s")
        yield executor
    assert not ray.is_initialized()


@pytest.fixture(scope="module")
def local_runs(data_root, tmp_path_factory) -> dict[int, Path]:
    """The benchmark run with the local backend on 1 and on 2 worker processes: ``{workers: out_dir}``."""
    root = tmp_path_factory.mktemp("local")
    runs = {}
    for workers in (1, 2):
        out = root / f"workers-{workers}"
        result = evaluate(POLICIES, benchmark_maps(data_root), "published", SEEDS, bench_config(out, workers=workers))
        assert result.resume.new == 8 and all(e.termination != "error" for e in result.episodes), [e.error for e in result.episodes]
        runs[workers] = out
    return runs


# ---------------------------------------------------------------------- same results on every backend
def test_local_workers_and_ray_give_the_same_episodes_and_files(data_root, local_runs, ray_instance, tmp_path):
    ray_out = tmp_path / "ray"
    started = time.perf_counter()
    on_ray = evaluate(POLICIES, benchmark_maps(data_root), "published", SEEDS, bench_config(ray_out, workers=2, backend="ray"))
    print(f"Ray benchmark: {time.perf_counter() - started:.1f} s")
    assert on_ray.resume.new == 8 and len(on_ray.episodes) == 8
    one, two = (EvaluationResult.load(local_runs[w]) for w in (1, 2))
    assert comparable(one) == comparable(two) == comparable(on_ray) == comparable(EvaluationResult.load(ray_out))
    assert {e.termination for e in on_ray.episodes} <= {"coverage_target", "exploration_complete", "max_steps", "policy_done"}
    assert stored_identities(local_runs[1]) == stored_identities(local_runs[2]) == stored_identities(ray_out)
    assert len(stored_identities(ray_out)) == 8
    manifest = json.loads((ray_out / "run.json").read_text())
    assert (manifest["config"]["backend"], manifest["config"]["address"]) == ("ray", None)


def test_a_run_resumes_under_the_other_backend_without_recomputing(data_root, local_runs, ray_instance):
    out = local_runs[2]
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "episodes").glob("*.json")}
    for where in ({"workers": 2, "backend": "ray"}, {"workers": 1, "backend": "local"}):
        resumed = evaluate(POLICIES, benchmark_maps(data_root), "published", SEEDS, bench_config(out, **where))
        assert (resumed.resume.reused, resumed.resume.new, resumed.resume.stale) == (8, 0, 0), where
        assert comparable(resumed) == comparable(EvaluationResult.load(local_runs[1]))
    assert {p.name: p.stat().st_mtime_ns for p in (out / "episodes").glob("*.json")} == stamps


def test_a_policy_factory_raising_in_a_ray_worker_fails_only_its_episodes(ray_instance, tmp_path):
    policies = [PolicySpec("exploding", factory=exploding_policy_factory), "nearest_frontier"]
    config = EvaluationConfig(max_steps=10, progress=False, out_dir=str(tmp_path), env_overrides={"predictor": "smoothing"},
                              workers=2, backend="ray")
    result = evaluate(policies, procedural_maps(1, "flat"), "published", SEEDS, config)
    by_policy: dict[str, list] = {}
    for e in result.episodes:
        by_policy.setdefault(e.key.policy, []).append(e)
    assert [e.termination for e in by_policy["exploding"]] == ["error", "error"]
    assert all(e.error == "RuntimeError: factory exploded in the worker" and e.trace["T"] == [] for e in by_policy["exploding"])
    assert all(e.termination != "error" and e.error is None and e.summary.steps > 0 for e in by_policy["nearest_frontier"])
    stored = {e.key.episode_id: e for e in EvaluationResult.load(tmp_path).episodes}
    assert len(stored) == 4 and all(stored[e.key.episode_id].error == e.error for e in result.episodes)


def test_a_job_that_cannot_reach_its_worker_is_recorded_as_failed_and_the_others_run(tmp_path):
    unpicklable = PolicySpec("lambda", factory=lambda env: None)  # a local lambda cannot be pickled to a spawned worker
    config = EvaluationConfig(max_steps=3, progress=False, out_dir=str(tmp_path), env_overrides={"predictor": "smoothing"}, workers=2)
    result = evaluate([unpicklable, "nearest_frontier"], procedural_maps(1, "flat"), "published", [0], config)
    records = {e.key.policy: e for e in result.episodes}
    assert records["lambda"].termination == "error" and "pickle" in records["lambda"].error.lower(), records["lambda"].error
    assert records["nearest_frontier"].termination == "max_steps" and records["nearest_frontier"].summary.steps == 3
    assert {e.key.policy: e.termination for e in EvaluationResult.load(tmp_path).episodes} == {"lambda": "error", "nearest_frontier": "max_steps"}


def test_local_pool_workers_share_the_cores_instead_of_each_taking_all_of_them(tmp_path):
    """torch's default of one thread per core in each worker oversubscribed a 2-core machine 3-4x per episode."""
    assert [threads_per_worker(w, cpus=8) for w in (1, 2, 3, 8, 16)] == [8, 4, 2, 1, 1]
    config = EvaluationConfig(max_steps=3, progress=False, out_dir=None, env_overrides={"predictor": "smoothing"}, workers=2)
    result = evaluate([PolicySpec("threads", factory=thread_report_factory)], procedural_maps(1, "flat"), [None], [0, 1], config)
    expected = threads_per_worker(2)
    assert [e.error for e in result.episodes] == [f"RuntimeError: threads torch={expected} omp={expected}"] * 2


# ---------------------------------------------------------------------- choosing a backend
def test_make_executor_chooses_the_backend_and_refuses_unknown_ones(monkeypatch):
    assert isinstance(make_executor("local", 3, None), LocalProcessExecutor)
    with pytest.raises(ConfigError, match=r"unknown executor backend 'dask'; known backends: local, ray"):
        make_executor("dask", 1, None)
    with pytest.raises(ConfigError, match="only the ray backend connects"):
        make_executor("local", 1, "10.0.0.5:6379")
    with pytest.raises(ConfigError, match="must be HOST:PORT"):
        check_backend("ray", "10.0.0.5")
    with pytest.raises(ConfigError, match=r"EvaluationConfig \(backend 'nope'.*unknown executor backend"):
        EvaluationConfig(backend="nope")
    monkeypatch.setitem(sys.modules, "ray", None)  # as if ray were not installed
    with pytest.raises(ConfigError, match=r"needs the ray package.*pip install 'senseexpo_gym\[ray\]'"):
        make_executor("ray", 2, None)
    with pytest.raises(ConfigError, match=r"pip install 'senseexpo_gym\[ray\]'"):
        RayExecutor(2)


# ---------------------------------------------------------------------- sweeps
def test_a_sweep_grid_expands_into_one_labelled_policy_per_combination():
    specs = expand_grid({"senseexpo_frontier": {"gain_weight_m2_per_m": [0.5, 1.0, 2.0], "switch_margin": [0.0, 0.2]},
                         "nearest_frontier": {}, "random_frontier": None})
    names = [s.name for s in specs]
    assert len(specs) == 8 and len(set(names)) == 8
    assert names[:2] == ["senseexpo_frontier[gain_weight_m2_per_m=0.5,switch_margin=0.0]",
                         "senseexpo_frontier[gain_weight_m2_per_m=0.5,switch_margin=0.2]"]
    assert names[-2:] == ["nearest_frontier", "random_frontier"]
    assert specs[1].overrides == {"gain_weight_m2_per_m": 0.5, "switch_margin": 0.2} and specs[1].registered_name == "senseexpo_frontier"
    assert specs[-1] == PolicySpec("random_frontier")
    single = expand_grid({"senseexpo_frontier": {"variant": "algorithm1"}})
    assert [s.name for s in single] == ["senseexpo_frontier[variant=algorithm1]"]


@pytest.mark.parametrize(("grid", "fragments"), [
    ({"senseexpo_frontier": {"gain_weight": [0.5], "hysteresis": [0.0]}},
     ["policy 'senseexpo_frontier' has no parameter 'gain_weight'", "did you mean 'gain_weight_m2_per_m'", "switch_margin"]),
    ({"nearest_frontier": {"switch_margin": [0.1]}}, ["policy 'nearest_frontier' has no parameter 'switch_margin'", "min_region_cells"]),
    ({"no_such_policy": {}}, ["unknown policy 'no_such_policy'", "nearest_frontier"]),
    ({"senseexpo_frontier": {"switch_margin": []}}, ["parameter 'switch_margin': the value list is empty"]),
    ({"senseexpo_frontier": {"switch_margin": [0.1, 0.1]}}, ["same policy point twice: senseexpo_frontier[switch_margin=0.1]"]),
    ({}, ["'policies' must map at least one policy"]),
])
def test_a_bad_sweep_grid_is_refused_naming_the_policy_and_parameter(grid, fragments):
    with pytest.raises(ConfigError) as error:
        expand_grid(grid)
    for fragment in fragments:
        assert fragment in str(error.value)


def test_a_sweep_file_gives_policies_and_seeds_and_refuses_unknown_keys(tmp_path):
    path = tmp_path / "grid.yaml"
    path.write_text("policies:\n  senseexpo_frontier: {switch_margin: [0.0, 0.2]}\n  nearest_frontier: {}\nseeds: [0, 1, 2]\n")
    sweep = load_sweep(path)
    assert [s.name for s in sweep.policies] == ["senseexpo_frontier[switch_margin=0.0]", "senseexpo_frontier[switch_margin=0.2]", "nearest_frontier"]
    assert sweep.seeds == [0, 1, 2]
    with pytest.raises(ConfigError, match=r"unknown keys \['maps'\]"):
        parse_sweep({"policies": {"nearest_frontier": {}}, "maps": ["kth"]})
    with pytest.raises(ConfigError, match="seeds"):
        parse_sweep({"policies": {"nearest_frontier": {}}, "seeds": ["zero"]})


def test_cli_runs_a_sweep_with_one_episode_file_per_grid_point(tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text("policies:\n  senseexpo_frontier: {switch_margin: [0.0, 0.2]}\n  nearest_frontier: {}\nseeds: [0]\n")
    out = tmp_path / "out"
    assert bench_main(["--maps", "procedural:flat:1", "--sweep", str(grid), "--max-steps", "5", "--predictor", "smoothing",
                       "--out", str(out), "--no-progress"]) == 0
    assert sorted(json.loads((out / "run.json").read_text())["policies"]) == [
        "nearest_frontier", "senseexpo_frontier[switch_margin=0.0]", "senseexpo_frontier[switch_margin=0.2]"]
    assert sorted(p.name for p in (out / "episodes").glob("*.json")) == [
        "nearest_frontier__procedural-flat-flat-0__start-0__seed-0.json",
        "senseexpo_frontier_switch_margin_0.0___procedural-flat-flat-0__start-0__seed-0.json",
        "senseexpo_frontier_switch_margin_0.2___procedural-flat-flat-0__start-0__seed-0.json",
    ]


# ---------------------------------------------------------------------- CLI errors
def run_bench(argv: list[str]) -> int:
    """``senseexpo-bench``'s exit status on ``argv``, run in-process (argparse's SystemExit included)."""
    try:
        return bench_main(argv)
    except SystemExit as exit_:
        return exit_.code


@pytest.mark.parametrize(("argv", "fragment"), [
    (["--backend", "nope"], "argument --backend: invalid choice: 'nope'"),
    (["--backend", "ray", "--address", "no-port"], "--backend ray --address no-port: executor address 'no-port': must be HOST:PORT"),
    (["--address", "10.0.0.5:6379"], "only the ray backend connects to a cluster address"),
    (["--sweep", "{grid}", "--policies", "nearest_frontier"], "give one of them"),
    (["--sweep", "{grid}", "--seeds", "4"], "give them in one place"),
    (["--sweep", "{missing}"], "sweep file {missing} cannot be read"),
    (["--sweep", "{bad_grid}"], "policy 'senseexpo_frontier' has no parameter 'gain_weight'"),
])
def test_bad_executor_or_sweep_flags_give_one_line_and_exit_status_2(argv, fragment, tmp_path, capsys):
    names = {"grid": tmp_path / "grid.yaml", "bad_grid": tmp_path / "bad.yaml", "missing": tmp_path / "missing.yaml"}
    names["grid"].write_text("policies: {nearest_frontier: {}}\nseeds: [0]\n")
    names["bad_grid"].write_text("policies: {senseexpo_frontier: {gain_weight: [0.5, 1.0]}}\n")
    common = ["--maps", "procedural:flat:1", "--predictor", "none", "--no-progress", "--out", str(tmp_path / "out")]
    status = run_bench([token.format(**names) for token in argv] + common)
    err = capsys.readouterr().err
    assert status == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("senseexpo-bench: error: ") and fragment.format(**names) in err, err
    assert not (tmp_path / "out").exists()  # refused before any work


def test_an_address_where_no_ray_head_answers_is_refused_at_once(tmp_path, capsys):
    pytest.importorskip("ray")
    with socket.socket() as probe:  # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    started = time.perf_counter()
    status = run_bench(["--backend", "ray", "--address", f"127.0.0.1:{port}", "--maps", "procedural:flat:1", "--no-progress",
                        "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2 and len(err.splitlines()) == 1, err
    assert f"no Ray head answers at 127.0.0.1:{port}" in err and f"ray start --head --port={port}" in err, err
    assert time.perf_counter() - started < 10


def test_backend_ray_without_ray_installed_gives_one_line_naming_the_fix(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if ray were not installed
    status = run_bench(["--backend", "ray", "--maps", "procedural:flat:1", "--no-progress", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2 and err.splitlines() == [
        "senseexpo-bench: error: --backend ray: the ray backend needs the ray package, which is not installed; "
        "install it with pip install 'senseexpo_gym[ray]'"], err


def test_a_local_ray_run_starts_its_own_instance_whatever_ray_address_names(tmp_path):
    """Without --address the Ray backend starts a new local instance; it never joins the cluster RAY_ADDRESS (or the
    /tmp/ray record of an earlier `ray start`) names, which would refuse its num_cpus or hang on a dead head."""
    pytest.importorskip("ray")
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "senseexpo_gym.evaluation.cli", "--maps", "procedural:house:1", "--policies", "nearest_frontier",
            "--seeds", "0", "--max-steps", "30", "--predictor", "none", "--backend", "ray", "--workers", "1", "--out", str(out), "--no-progress"]
    env = {**os.environ, "RAY_ADDRESS": "127.0.0.1:9", "OMP_NUM_THREADS": "1"}
    done = subprocess.run(argv, cwd=Path(__file__).resolve().parents[1], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    (episode,) = EvaluationResult.load(out).episodes
    assert episode.termination != "error" and episode.summary.steps <= 30
