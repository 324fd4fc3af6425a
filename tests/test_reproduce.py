"""``benchmarks/reproduce.py``: every table and figure command in its tiny mode, on real maps and the shipped models.

Each command must write its README (the paper's figures beside ours, and the provenance), its CSV and its figures;
the numbers in the README must be those of the CSV; Table II's training must refuse a dataset drawn from test floors
before any work; Figs 9 / 10 drawn from stored runs must equal the figures of the run itself.
"""

from __future__ import annotations

import csv
import math
import statistics
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

import reproduce  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def rows_of(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as stream:
        return list(csv.DictReader(stream))


def assert_provenance(readme: str, command: str) -> None:
    assert f"- Command: `python benchmarks/reproduce.py {command}" in readme
    for field in ("- Code: senseexpo_gym", "- Machine:", "wall time"):
        assert field in readme, field
    assert "Tiny mode" in readme


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> Path:
    """One work folder for the module: the tiny datasets one command makes, the next reuses."""
    return tmp_path_factory.mktemp("reproduce-work")


def test_table1_tiny(work: Path, tmp_path: Path, one_torch_thread: None) -> None:
    out = tmp_path / "table1"
    assert reproduce.main(["table1", "--tiny", "--out", str(out), "--work", str(work)]) == 0
    readme = (out / "README.md").read_text()
    assert_provenance(readme, "table1 --tiny")
    rows = rows_of(out / "table1.csv")
    kth = {r["predictor"]: r for r in rows if r["table"] == "kth-test"}
    for spec in ("senseexpo-s", "unet-s", "lama-s", "none", "smoothing", "senseexpo-s-bce"):
        assert 0 < float(kth[spec]["psnr"]) < 60 and 0 <= float(kth[spec]["ssim"]) <= 1, spec
    # every paper row is in the table, the M / L ones marked untrained, and our S row beside the paper's 9.026 / 0.718
    assert kth["senseexpo-s"]["paper_psnr"] == "9.026" and kth["senseexpo-s"]["paper_ssim"] == "0.718"
    assert sum(r["predictor"] == reproduce.NOT_TRAINED for r in rows if r["table"] == "kth-test") == 6
    assert f"| S | SenseExpoNet | senseexpo-s | 699K | {float(kth['senseexpo-s']['psnr']):.3f} |" in readme
    assert {r["table"] for r in rows} >= {"houseexpo-test", "houseexpo-global", "calibration kth-test", "calibration houseexpo-test"}
    assert {r["paradigm"] for r in rows if r["table"] == "houseexpo-global"} == {"global", "local"}
    # the verdict against the prior is the comparison it claims, on every split
    for split in ("kth-test", "houseexpo-test"):
        calibration = {r["predictor"]: r for r in rows if r["table"] == f"calibration {split}"}
        prior = calibration["none"]
        assert math.isclose(float(prior["nll"]), math.log(2), rel_tol=1e-6)
        for spec, row in calibration.items():
            if spec in reproduce.TABLE1_BASELINES:
                continue
            beats = float(row["psnr"]) > float(prior["psnr"]) and float(row["nll"]) < float(prior["nll"])
            assert row["beats_prior"] == ("yes" if beats else "no"), (split, spec)
    assert (out / "predictions.png").read_bytes()[:8] == PNG_MAGIC


def test_table2_tiny_and_its_split_guard(work: Path, tmp_path: Path, one_torch_thread: None) -> None:
    out = tmp_path / "table2"
    variants = ["senseexpo-backbone-s", "senseexpo-s"]
    assert reproduce.main(["table2", "--tiny", "--variants", *variants, "--seeds", "0", "1", "--out", str(out), "--work", str(work)]) == 0
    runs = rows_of(out / "table2.csv")
    assert sorted((r["arch"], r["seed"]) for r in runs) == sorted((a, s) for a in variants for s in ("0", "1"))
    assert all(r["steps"] == "2" for r in runs)
    readme = (out / "README.md").read_text()
    assert_provenance(readme, "table2 --tiny")
    for arch in variants:
        psnr = [float(r["psnr"]) for r in runs if r["arch"] == arch]
        assert f"| 2 | 2 ± 0 | {statistics.fmean(psnr):.3f} ± {statistics.stdev(psnr):.3f} |" in readme, arch  # seeds, steps, PSNR
    assert "| 9.026 | 0.718 |" in readme  # the paper's full model beside ours
    # the loss it states is the one the runs had: ResNetPL only where its weights were present (not on this machine)
    assert all(r["resnet_pl"] == "False" for r in runs) and "ResNetPL off: no ADE20k weights here" in readme
    # a second run resumes: nothing retrains, the same checkpoints are scored again
    assert reproduce.main(["table2", "--tiny", "--variants", "senseexpo-s", "--seeds", "0", "--out", str(tmp_path / "again"),
                           "--work", str(work)]) == 0
    again = rows_of(tmp_path / "again" / "table2.csv")[0]
    first = next(r for r in runs if r["arch"] == "senseexpo-s" and r["seed"] == "0")
    assert (again["train_s"], again["psnr"]) == (first["train_s"], first["psnr"])
    # --no-train: the finished runs are scored as before, a seed never trained is listed as left out and does not train
    partial = tmp_path / "partial"
    assert reproduce.main(["table2", "--tiny", "--no-train", "--variants", "senseexpo-s", "--seeds", "0", "7", "--out", str(partial),
                           "--work", str(work)]) == 0
    scored = rows_of(partial / "table2.csv")
    assert [(r["seed"], r["psnr"]) for r in scored] == [("0", first["psnr"])]
    assert "1 of 2 runs are not trained to their budget yet and are left out (senseexpo-s seed 7)" in (partial / "README.md").read_text()
    assert not (work / "runs" / "senseexpo-s-seed7.pt").exists()
    # the KTH test windows as training data: refused before any work, nothing written
    refused = tmp_path / "refused"
    code = reproduce.main(["table2", "--tiny", "--train-data", str(work / "datasets" / "kth-test-tiny"), "--out", str(refused),
                           "--work", str(tmp_path / "refused-work")])
    assert code == 2 and not refused.exists() and not (tmp_path / "refused-work").exists()


def test_table4_tiny(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from senseexpo_gym.evaluation import fingerprint

    # a commit made while a command runs (here: just before it writes its README) must not be named as the code that
    # made its result
    checkout = {"commit": "at-start"}
    monkeypatch.setattr(fingerprint, "describe_code", lambda: f"senseexpo_gym 0.1.0 (commit {checkout['commit']})")
    write_results = reproduce.finish

    def committed_meanwhile(*args: object, **kwargs: object) -> int:
        checkout["commit"] = "made-meanwhile"
        return write_results(*args, **kwargs)

    monkeypatch.setattr(reproduce, "finish", committed_meanwhile)
    out = tmp_path / "table4"
    assert reproduce.main(["table4", "--tiny", "--threads", "1", "--out", str(out)]) == 0
    rows = rows_of(out / "table4.csv")
    paths = {r["path"] for r in rows}
    assert {"eager", "channels-last", "torchscript"} <= paths
    for row in rows:
        low, median, high = float(row["min_ms"]), float(row["median_ms"]), float(row["max_ms"])
        assert 0 < low <= median <= high and row["runs"] == "3"
    readme = (out / "README.md").read_text()
    assert "| Jetson AGX Orin (32 GB) | CPU | 10 | 332.010 |" in readme
    assert_provenance(readme, "table4 --tiny")
    assert "commit at-start" in readme and "made-meanwhile" not in readme


def test_table4_refuses_too_few_runs(tmp_path: Path) -> None:
    assert reproduce.main(["table4", "--runs", "10", "--out", str(tmp_path / "t4")]) == 2
    assert not (tmp_path / "t4").exists()


def test_figs9_10_tiny_and_from_stored_runs(work: Path, tmp_path: Path, one_torch_thread: None) -> None:
    out = tmp_path / "figs"
    figs_work = work / "figs"
    assert reproduce.main(["figs9-10", "--tiny", "--workers", "1", "--out", str(out), "--work", str(figs_work)]) == 0
    rows = rows_of(out / "figs9_10.csv")
    assert sorted({r["policy"] for r in rows}) == sorted(reproduce.FIGURE_POLICIES)
    assert {r["dataset"] for r in rows} == {"kth", "mrpb"}
    assert len(rows) == 2 * len(reproduce.FIGURE_POLICIES)
    for name in ("curves_kth.png", "curves_mrpb.png"):
        assert (out / name).read_bytes()[:8] == PNG_MAGIC
    readme = (out / "README.md").read_text()
    assert "-67.9 % vs MapEx" in readme and "-92.5 % vs frontier" in readme and "-77.1 % vs frontier" in readme
    assert_provenance(readme, "figs9-10 --tiny")
    # the same figures drawn from the stored episode folders, running nothing
    stored = tmp_path / "stored"
    folders = sorted(str(p) for p in figs_work.iterdir() if p.is_dir())
    assert reproduce.main(["figs9-10", "--tiny", "--from-results", *folders, "--out", str(stored)]) == 0
    def key(row: dict[str, str]) -> tuple[str, ...]:
        return row["policy"], row["dataset"], row["map"], row["start"], row["seed"]

    assert sorted(rows_of(stored / "figs9_10.csv"), key=key) == sorted(rows, key=key)
    assert "read from stored runs" in (stored / "README.md").read_text()
