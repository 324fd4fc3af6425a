"""What the README tells users to run, run as they would: the main job, ``--retry-errors``, a Ray cluster at ``--address``, the ``--max-steps`` default.

The main job is read from README.md (its line starting with ``.venv/bin/senseexpo-bench --quick``)
and run as written in a temporary folder, with this checkout's package imported; it is the one
expensive test here (about 40 s on 2 idle cores). The others use one procedural flat, a few
dozen steps and the smoothing predictor, or only parse flags.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Iterator

import pytest

from senseexpo_gym.envs.config import ExplorationConfig
from senseexpo_gym.evaluation import cli
from senseexpo_gym.evaluation.results import EvaluationResult
from senseexpo_gym.policies.random_frontier import RandomFrontierPolicy

REPO_ROOT = Path(__file__).resolve().parents[1]
README = REPO_ROOT / "README.md"
MAIN_JOB_PREFIX = ".venv/bin/senseexpo-bench --quick"
#: Columns of summaries.csv that hold fractions of a region (each in [0, 1]).
FRACTION_COLUMNS = ("final_coverage", "final_map_coverage", "final_map_accuracy", "final_correct_map_coverage",
                    "final_prediction_accuracy", "final_occupied_iou", "coverage_auc", "map_coverage_auc")
#: A tiny benchmark for the flag tests: one procedural flat, two policies, 50 steps, no learned predictor, in this process.
TINY_RUN = ["--maps", "procedural:flat:1", "--policies", "nearest_frontier", "random_frontier", "--max-steps", "50",
            "--predictor", "smoothing", "--workers", "1", "--no-progress"]


def this_package_env() -> dict[str, str]:
    """This process's environment with the checkout's package first on ``PYTHONPATH`` (whatever the venv has installed)."""
    paths = [str(REPO_ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}


def venv_executable(command: str) -> Path:
    """A README command's ``.venv/bin/NAME`` as the NAME next to this interpreter (the tests run in the venv the README sets up)."""
    path = Path(sys.executable).parent / Path(command).name
    assert path.is_file(), f"{command}: no {path} (install the package with its test extras: pip install -e '.[test]')"
    return path


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def free_loopback_port() -> int:
    """A TCP port nothing listens on at 127.0.0.1 (the OS picks it; free when this returns)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


# ---------------------------------------------------------------------- the README's main job
def readme_main_job() -> list[str]:
    """The README's main-job command line (its line starting with :data:`MAIN_JOB_PREFIX`, the comment dropped) as argv."""
    lines = [line for line in README.read_text().splitlines() if line.startswith(MAIN_JOB_PREFIX)]
    assert len(lines) == 1, f"README.md should hold one line starting with {MAIN_JOB_PREFIX!r}, found {lines}"
    return shlex.split(lines[0], comments=True)


def readme_quick_promises() -> dict[str, Any]:
    """What the README's paragraph on ``--quick`` says the job runs: offices, houses, episodes, the policies, replays."""
    text = " ".join(README.read_text().split())
    paragraph = text[text.index("`senseexpo-bench --quick` ("):][:900]
    offices, houses = map(int, re.search(r"(\d+) procedural office \+ (\d+) procedural houses", paragraph).groups())
    episodes = int(re.search(r"(\d+) episodes", paragraph).group(1))
    policies = re.search(r"policies ([a-z_, ]+) and one replay each", paragraph).group(1).replace(" and", ",").split(", ")
    return {"houses": houses, "offices": offices, "episodes": episodes, "policies": [p.strip() for p in policies]}


def test_the_readme_main_job_runs_as_written_and_writes_every_promised_output(tmp_path):
    argv = readme_main_job()
    promised = readme_quick_promises()
    assert promised["policies"] == list(cli.QUICK_POLICIES), promised
    out = tmp_path / argv[argv.index("--out") + 1]
    started = time.perf_counter()
    done = subprocess.run([str(venv_executable(argv[0])), *argv[1:]], cwd=tmp_path, env=this_package_env(),
                          capture_output=True, text=True, timeout=900)
    print(f"README main job: {time.perf_counter() - started:.1f} s")
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"{promised['episodes']} episodes (0 failed, at most {cli.QUICK_MAX_STEPS} steps each)" in done.stdout, done.stdout[-2000:]

    rows = read_csv(out / "summaries.csv")
    maps = {(row["dataset"], row["map"]) for row in rows}
    assert sorted(dataset for dataset, _ in maps) == ["procedural-house"] * promised["houses"] + ["procedural-office"] * promised["offices"]
    keys = [(row["policy"], row["map"], row["seed"]) for row in rows]
    assert len(keys) == len(set(keys)) == promised["episodes"]  # one row per (policy, map, seed): published starts are one per map
    assert set(keys) == {(policy, name, "0") for policy in cli.QUICK_POLICIES for _, name in maps}
    for row in rows:
        assert row["termination"] in ("exploration_complete", "coverage_target", "max_steps") and row["error"] == "", row
        assert 0 < int(row["steps"]) <= cli.QUICK_MAX_STEPS, row
        assert row["env_predictor"] == ExplorationConfig().predictor, row  # the env's shipped SenseExpoNet-S
        for column in FRACTION_COLUMNS:
            assert 0.0 <= float(row[column]) <= 1.0, (column, row)
        assert float(row["final_coverage"]) <= float(row["final_map_coverage"]) + 1e-12, row  # map coverage never below coverage
    assert any(row["termination"] != "max_steps" for row in rows), "no episode of the quick job reached the env's end"

    table = (out / "time_to_coverage.md").read_text()
    for policy in cli.QUICK_POLICIES:
        assert f"| {policy} |" in table, policy
    manifest = json.loads((out / "run.json").read_text())
    assert (manifest["config"]["max_steps"], manifest["config"]["workers"]) == (cli.QUICK_MAX_STEPS, cli.QUICK_WORKERS)
    assert len(manifest["episodes"]) == promised["episodes"] and sorted(manifest["policies"]) == sorted(cli.QUICK_POLICIES)
    figures = [tmp_path / line.removeprefix("figure: ") for line in done.stdout.splitlines() if line.startswith("figure: ")]
    assert sorted(path.name for path in figures) == ["curves_procedural-house.png", "curves_procedural-office.png"]
    for path in figures:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", path
    # one replay per policy (its first episode, rendered as it ran), and the report that shows it all, printed last
    replays = sorted((out / "replays").glob("*.gif"))
    assert sorted(p.name.split("__")[0] for p in replays) == sorted(cli.QUICK_POLICIES)
    assert all(p.read_bytes()[:6] in (b"GIF87a", b"GIF89a") for p in replays)
    report = Path(done.stdout.strip().splitlines()[-1].removeprefix("report: "))
    assert report == (out / "report.html").resolve() and report.is_file()
    assert all(f"replays/{p.name}" in report.read_text() for p in replays)


# ---------------------------------------------------------------------- --retry-errors
def test_retry_errors_reruns_only_the_failed_episode_and_a_plain_rerun_keeps_it_failed(tmp_path, monkeypatch, capsys):
    out = tmp_path / "bench"
    argv = [*TINY_RUN, "--out", str(out)]

    def broken_draw(self, view, allowed):
        raise RuntimeError("frontier draw broken on purpose")

    with monkeypatch.context() as patch:
        patch.setattr(RandomFrontierPolicy, "select_goal", broken_draw)
        assert cli.main(argv) == 1
    first = capsys.readouterr()
    assert "0 episodes reused, 2 new, 0 recomputed" in first.out
    assert "episode random_frontier" in first.err and "RuntimeError: frontier draw broken on purpose" in first.err, first.err
    assert "1 of 2 episodes failed" in first.err and "--retry-errors" in first.err, first.err
    files = {path.name.split("__")[0]: path for path in (out / "episodes").glob("*.json")}
    assert sorted(files) == ["nearest_frontier", "random_frontier"]
    stamps = {name: path.stat().st_mtime_ns for name, path in files.items()}

    # The cause is gone, but without --retry-errors the failure is loaded as it was, not rerun.
    assert cli.main(argv) == 1
    again = capsys.readouterr()
    assert "2 episodes reused, 0 new, 0 recomputed" in again.out and "retried" not in again.out
    assert "RuntimeError: frontier draw broken on purpose" in again.err
    assert {name: path.stat().st_mtime_ns for name, path in files.items()} == stamps
    assert [row["error"] for row in read_csv(out / "summaries.csv") if row["policy"] == "random_frontier"] == [
        "RuntimeError: frontier draw broken on purpose"]

    assert cli.main([*argv, "--retry-errors"]) == 0
    retried = capsys.readouterr()
    assert "1 episodes reused, 0 new, 0 recomputed, 1 failed episodes retried" in retried.out, retried.out
    assert "2 episodes (0 failed" in retried.out and retried.err == ""
    assert files["nearest_frontier"].stat().st_mtime_ns == stamps["nearest_frontier"]  # the finished episode was not rerun
    assert files["random_frontier"].stat().st_mtime_ns != stamps["random_frontier"]
    rows = {row["policy"]: row for row in read_csv(out / "summaries.csv")}
    assert rows["random_frontier"]["error"] == "" and rows["random_frontier"]["termination"] != "error"
    assert int(rows["random_frontier"]["steps"]) > 0


# ---------------------------------------------------------------------- --backend ray --address
def stop_process_group(process: subprocess.Popen, grace_s: float = 5.0) -> None:
    """End ``process`` and every process of its group (a Ray head's GCS, raylet, agents, workers): SIGTERM, then SIGKILL."""
    for sig, wait_s in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 10.0)):
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            break
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            process.poll()
            try:
                os.killpg(process.pid, 0)  # raises once no process of the group is left
            except ProcessLookupError:
                return
            time.sleep(0.2)


@pytest.fixture()
def ray_head() -> Iterator[str]:
    """A Ray head on a free loopback port (1 CPU, no dashboard) importing this checkout's package; yields its address.

    Started as ``ray start --head --block`` in a process group of its own and stopped by signalling that group,
    not with ``ray stop``, which ends every Ray process on the machine (other test runs' too). Its temp folder is
    its own (short: Ray's socket paths must fit in 107 bytes), so no ``ray.init()`` elsewhere finds this head.
    """
    pytest.importorskip("ray")
    ray = venv_executable("ray")
    port = free_loopback_port()
    temp_dir = Path(tempfile.mkdtemp(prefix="rayhead-"))
    log_path = temp_dir / "ray-start.log"
    command = [str(ray), "start", "--head", f"--port={port}", "--node-ip-address=127.0.0.1", "--num-cpus=1",
               "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp_dir}",
               f"--dashboard-port={free_loopback_port()}",
               f"--dashboard-agent-listen-port={free_loopback_port()}", "--block"]
    with log_path.open("w") as log:
        head = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=this_package_env(), start_new_session=True)
    try:
        started = time.perf_counter()
        deadline = time.monotonic() + 180
        while "Ray runtime started" not in log_path.read_text():
            if head.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"ray start --head did not start (exit status {head.poll()}):\n{log_path.read_text()[-3000:]}")
            time.sleep(0.2)
        print(f"Ray head up in {time.perf_counter() - started:.1f} s")
        yield f"127.0.0.1:{port}"
    finally:
        stop_process_group(head)
        shutil.rmtree(temp_dir, ignore_errors=True)
    with pytest.raises(ProcessLookupError):
        os.killpg(head.pid, 0)  # nothing of the head is left running


def comparable(result: EvaluationResult) -> list:
    """Every episode's key, termination, error and trace without wall-clock times, in episode order."""
    return sorted(((e.key.episode_id, e.termination, e.error, {c: v for c, v in e.trace.items() if c != "step_wall_s"})
                   for e in result.episodes), key=lambda row: row[0])


def test_backend_ray_at_a_running_head_gives_the_local_backends_episodes(ray_head, tmp_path):
    bench = [*TINY_RUN, "--seeds", "0", "1"]
    on_ray, local = tmp_path / "ray", tmp_path / "local"
    started = time.perf_counter()
    done = subprocess.run([str(venv_executable("senseexpo-bench")), *bench, "--backend", "ray", "--address", ray_head, "--out", str(on_ray)],
                          cwd=tmp_path, env=this_package_env(), capture_output=True, text=True, timeout=600)
    print(f"senseexpo-bench on the Ray head: {time.perf_counter() - started:.1f} s")
    assert done.returncode == 0, done.stderr[-3000:]
    assert "0 episodes reused, 4 new, 0 recomputed" in done.stdout and "4 episodes (0 failed" in done.stdout, done.stdout[-2000:]
    assert cli.main([*bench, "--backend", "local", "--out", str(local)]) == 0

    ray_result, local_result = EvaluationResult.load(on_ray), EvaluationResult.load(local)
    assert len(ray_result.episodes) == 4 and all(e.termination != "error" for e in ray_result.episodes), [e.error for e in ray_result.episodes]
    assert comparable(ray_result) == comparable(local_result)
    assert [e.fingerprint for e in ray_result.episodes] == [e.fingerprint for e in local_result.episodes]  # resumable under either
    manifest = json.loads((on_ray / "run.json").read_text())
    assert (manifest["config"]["backend"], manifest["config"]["address"]) == ("ray", ray_head)


# ---------------------------------------------------------------------- the --max-steps default
@pytest.mark.parametrize(("argv", "max_steps"), [
    (["--maps", "kth"], cli.REAL_MAP_MAX_STEPS),
    (["--maps", "procedural:house:2", "mrpb"], cli.REAL_MAP_MAX_STEPS),  # one real map collection is enough
    (["--maps", "{kth_floor}"], cli.REAL_MAP_MAX_STEPS),  # a map file or folder is a real map
    (["--maps", "procedural:house:2", "procedural:office:1"], cli.QUICK_MAX_STEPS),
    (["--quick"], cli.QUICK_MAX_STEPS),
    ([], cli.QUICK_MAX_STEPS),  # no --maps is --quick
    (["--maps", "kth", "--max-steps", "500"], 500),
])
def test_the_max_steps_default_is_the_results_docs_3000_on_real_maps_and_1000_on_procedural_ones(argv, max_steps, data_root, monkeypatch):
    monkeypatch.setenv("SENSEEXPO_DATA", str(data_root))
    args = cli.build_parser().parse_args([token.format(kth_floor=data_root / "kth" / "grids" / "50052751") for token in argv])
    maps, quick = cli.chosen_maps(args)
    assert cli.resolve_max_steps(args, maps, quick) == max_steps
    assert (cli.REAL_MAP_MAX_STEPS, cli.QUICK_MAX_STEPS) == (3000, 1000)  # the cap of docs/results/ and the quick job's


def test_the_help_and_the_readme_name_both_max_steps_defaults():
    help_text = " ".join(cli.build_parser().format_help().split())
    assert "default 3000 when a map is a real map" in help_text and "1000 on procedural maps and with --quick" in help_text
    readme = " ".join(README.read_text().split())
    assert "the default `--max-steps` is 3000 on real maps" in readme and "1000 on procedural maps" in readme
