"""The test floors stay out of every entry point that trains, tunes, calibrates or draws training maps.

One source of truth (:mod:`senseexpo_gym.loaders.splits`): the fixed 11 KTH test floor ids and the
HouseExpo houses, identified by id from any path form. Each entry point is tried with a KTH test floor
given as its grid folder, as ``<id>/occ_map.npy``, as its XML, and through a partial data root (a
``kth/xml`` copy that holds test floors, with no ``kth/grids`` or only some of it); nothing here
trains: every refusal comes before any work.
"""

from __future__ import annotations

import importlib
import json
import shutil
import sys
from pathlib import Path
from typing import Any, Callable

import pytest

import senseexpo_gym.loaders as loaders
from senseexpo_gym.errors import ConfigError, MapFormatError
from senseexpo_gym.loaders import KTH_TEST_FLOORS, floor_id, is_test_floor, kth_xml_training_floors, list_collection, refuse_test_maps
from senseexpo_gym.loaders.splits import ROLE_FILE_NAMES, floor_ids, kth_test_floor_ids, which_test_set, without_test_floors
from senseexpo_gym.research.calibration import fit_predictor_temperature
from senseexpo_gym.research.cli import calibrate_main, dataset_main, eval_main, train_main
from senseexpo_gym.research.dataset import (
    DATASET_FORMAT,
    DATASET_FORMAT_VERSION,
    floor_fields,
    floor_name,
    generate_dataset,
    refuse_test_floors,
    split_maps,
    write_manifest,
)
from senseexpo_gym.research.train_rl import main as train_rl_main
from senseexpo_gym.rl.map_pool import MapPool, training_map_groups

REPO_ROOT = Path(__file__).resolve().parents[1]
#: The KTH test floor every path form names: it has a grid folder and an XML plan.
FLOOR = "50052748"
FLOOR_XML = Path("kth/xml/A0043022/50052748.xml")
#: Test floors copied into the partial data roots' kth/xml (FLOOR among them), and the grid folder a "some grids" root keeps.
PARTIAL_TEST_XMLS = (FLOOR_XML, Path("kth/xml/A0043034/50010535_PLAN1.xml"), Path("kth/xml/A0043035/50015847.xml"))
KEPT_GRID = "50052754"
#: A KTH XML training floor the "good" datasets list.
GOOD_XML = Path("kth/xml/A0043001/0510034693.xml")
FORMS = ("folder", "occ_map.npy", "xml", "partial-root")


# --------------------------------------------------------------------------- inputs


def form_path(data_root: Path, form: str) -> Path:
    """The KTH test floor FLOOR as the path form ``form`` gives it."""
    return {"folder": data_root / "kth" / "grids" / FLOOR, "occ_map.npy": data_root / "kth" / "grids" / FLOOR / "occ_map.npy",
            "xml": data_root / FLOOR_XML}[form]


def _link(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    target.symlink_to(source)


@pytest.fixture(scope="module")
def training_xmls(data_root) -> list[Path]:
    """Two KTH XML training floors (relative to the data root) that the partial roots also hold."""
    return [p.relative_to(data_root) for p in kth_xml_training_floors(data_root)[:2]]


@pytest.fixture(scope="module")
def partial_roots(data_root, training_xmls, tmp_path_factory) -> dict[str, Path]:
    """Partial data roots of symlinks, in tmp: ``no-grids`` (kth/xml with 3 test and 2 training floors, no kth/grids),
    ``some-grids`` (the same plus one other test floor's grid folder) and ``only-test`` (kth/xml with the 3 test floors only)."""
    base = tmp_path_factory.mktemp("partial_roots")
    roots = {name: base / name for name in ("no-grids", "some-grids", "only-test")}
    for name, root in roots.items():
        for relative in PARTIAL_TEST_XMLS + (() if name == "only-test" else tuple(training_xmls)):
            _link(data_root / relative, root / relative)
    _link(data_root / "kth" / "grids" / KEPT_GRID, roots["some-grids"] / "kth" / "grids" / KEPT_GRID)
    return roots


def make_dataset(folder: Path, floors: Any, floor_paths: list[str] | None, split: str = "custom") -> Path:
    """A dataset folder whose manifest lists ``floors`` / ``floor_paths`` (None: field absent); no shards (every guard runs first)."""
    manifest: dict[str, Any] = {"format": DATASET_FORMAT, "format_version": DATASET_FORMAT_VERSION, "split": split, "seed": 0,
                                "samples": 0, "window_cells": 64, "resolution_m": 0.1, "shards": []}
    if floors is not None:
        manifest["floors"] = manifest["floors_used"] = floors
    if floor_paths is not None:
        manifest["floor_paths"] = floor_paths
    folder.mkdir(parents=True)
    write_manifest(folder, manifest)
    return folder


def recorded_dataset(folder: Path, maps: list[Path], split: str = "custom") -> Path:
    """A dataset whose floor fields are what :func:`generate_dataset` records for ``maps`` (one sample per floor)."""
    fields = floor_fields(maps, [1] * len(maps))
    make_dataset(folder, fields["floors"], fields["floor_paths"], split)
    return folder


def dataset_drawn_from(data_root: Path, partial_roots: dict[str, Path], form: str, folder: Path) -> Path:
    """A dataset drawn from FLOOR in path form ``form``; an ``occ_map.npy`` one is recorded as the old generator did ("occ_map")."""
    if form == "partial-root":
        return recorded_dataset(folder, [partial_roots["no-grids"] / FLOOR_XML])
    path = form_path(data_root, form)
    if form == "occ_map.npy":
        return make_dataset(folder, ["occ_map"], [str(path)])
    return recorded_dataset(folder, [path])


def run_cli(main: Callable[[list[str]], int], argv: list[str]) -> int:
    """The exit status of an in-process CLI (argparse's SystemExit included)."""
    try:
        return main(argv)
    except SystemExit as exit_:
        return int(exit_.code)


def assert_refused(capsys, status: int, *fragments: str) -> None:
    """Exit status 2 with one stderr line holding every fragment."""
    err = capsys.readouterr().err
    assert status == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, err


@pytest.fixture(scope="module")
def benchmarks(tmp_path_factory) -> tuple[Any, Any]:
    """``benchmarks/tune_senseexpo.py`` and ``benchmarks/tune_tour.py`` as modules (both import tuning_common by name)."""
    sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
    try:
        return importlib.import_module("tune_senseexpo"), importlib.import_module("tune_tour")
    finally:
        sys.path.remove(str(REPO_ROOT / "benchmarks"))


# --------------------------------------------------------------------------- one attempt per entry point


def attempt_dataset(form: str, data_root: Path, roots: dict[str, Path], tmp_path: Path, capsys, monkeypatch, benchmarks) -> None:
    """senseexpo-dataset: its generator refuses a test floor for the train split; a partial root gives no test floor."""
    if form != "partial-root":
        out = tmp_path / "ds"
        with pytest.raises(ConfigError, match=f"split='train'.*KTH test floor '{FLOOR}'"):
            generate_dataset([form_path(data_root, form)], out, samples=1, seed=0, split="train", window_cells=16)
        assert not out.exists()
        return
    out = tmp_path / "ds"
    status = run_cli(dataset_main, ["--split", "train", "--samples", "1", "--window-cells", "16", "--data-root", str(roots["only-test"]),
                                    "--out", str(out), "--no-progress"])
    assert_refused(capsys, status, "split 'train': no KTH XML training floor", str(roots["only-test"].resolve() / "kth" / "xml"))
    assert not (out / "manifest.json").exists()


def attempt_split_maps(form: str, data_root: Path, roots: dict[str, Path], tmp_path: Path, capsys, monkeypatch, benchmarks) -> None:
    """split_maps("train"): its listing never holds a test floor, and a test floor slipped into the listing is refused."""
    if form != "partial-root":
        monkeypatch.setattr(loaders, "kth_xml_training_floors", lambda root=None: [form_path(data_root, form)])
        with pytest.raises(ConfigError, match=f"split 'train'.*KTH test floor '{FLOOR}'"):
            split_maps("train", data_root)
        return
    for name in ("no-grids", "some-grids"):
        floors = split_maps("train", roots[name])
        assert sorted(p.name for p in floors) == sorted(p.name for p in (roots[name] / "kth" / "xml").glob("*/*.xml")
                                                         if p.stem not in KTH_TEST_FLOORS), name
        assert len(floors) == 2 and not any(is_test_floor(p) for p in floors), name
    with pytest.raises(ConfigError, match="no KTH XML training floor"):
        split_maps("train", roots["only-test"])


def attempt_train(form: str, data_root: Path, roots: dict[str, Path], tmp_path: Path, capsys, monkeypatch, benchmarks) -> None:
    """senseexpo-train refuses a dataset drawn from the test floor, as training data and as validation data."""
    if form == "partial-root":
        monkeypatch.setenv("SENSEEXPO_DATA", str(roots["no-grids"]))
    drawn = dataset_drawn_from(data_root, roots, form, tmp_path / "drawn")
    good = recorded_dataset(tmp_path / "good", [data_root / GOOD_XML])
    out = tmp_path / "m.pt"
    assert_refused(capsys, run_cli(train_main, ["--data", str(drawn), "--out", str(out), "--steps", "1", "--no-progress"]),
                   "KTH test floors", FLOOR, "refusing it for training")
    assert_refused(capsys, run_cli(train_main, ["--data", str(good), "--val-data", str(drawn), "--out", str(out), "--steps", "1", "--no-progress"]),
                   "KTH test floors", FLOOR, "refusing it for validation")
    assert not out.exists()


def attempt_calibrate(form: str, data_root: Path, roots: dict[str, Path], tmp_path: Path, capsys, monkeypatch, benchmarks) -> None:
    """senseexpo-calibrate refuses to fit temperatures on a dataset drawn from the test floor."""
    if form == "partial-root":
        monkeypatch.setenv("SENSEEXPO_DATA", str(roots["no-grids"]))
    drawn = dataset_drawn_from(data_root, roots, form, tmp_path / "drawn")
    out = tmp_path / "t.json"
    status = run_cli(calibrate_main, ["--checkpoints", "unet-s", "--data", str(drawn), "--out", str(out)])
    assert_refused(capsys, status, "KTH test floors", FLOOR, "refusing it for fitting temperatures")
    assert not out.exists()


def attempt_eval_fit_data(form: str, data_root: Path, roots: dict[str, Path], tmp_path: Path, capsys, monkeypatch, benchmarks) -> None:
    """senseexpo-eval-predictor --calibration --fit-data refuses a fit set drawn from the test floor (before scoring anything)."""
    if form == "partial-root":
        monkeypatch.setenv("SENSEEXPO_DATA", str(roots["no-grids"]))
    drawn = dataset_drawn_from(data_root, roots, form, tmp_path / "drawn")
    scored = recorded_dataset(tmp_path / "scored", [data_root / "kth" / "grids" / KEPT_GRID], split="test")  # scoring on test floors is fine
    status = run_cli(eval_main, ["--checkpoints", "unet-s", "--data", str(scored), "--calibration", "--fit-data", str(drawn),
                                 "--out", str(tmp_path / "table")])
    assert_refused(capsys, status, "KTH test floors", FLOOR, "refusing it for fitting temperatures (--fit-data)")
    assert not list(tmp_path.glob("table*"))


def attempt_fit_temperature(form: str, data_root: Path, roots: dict[str, Path], tmp_path: Path, capsys, monkeypatch, benchmarks) -> None:
    """The library's fit_predictor_temperature refuses the dataset before asking the predictor for one logit."""
    if form == "partial-root":
        monkeypatch.setenv("SENSEEXPO_DATA", str(roots["no-grids"]))
    drawn = dataset_drawn_from(data_root, roots, form, tmp_path / "drawn")

    class NeverAsked:
        def predict_logits(self, windows):
            raise AssertionError("the guard must refuse the dataset first")

    with pytest.raises(ConfigError, match=f"KTH test floors .*{FLOOR}.*refusing it for fitting temperatures"):
        fit_predictor_temperature(NeverAsked(), drawn)


def attempt_train_rl(form: str, data_root: Path, roots: dict[str, Path], tmp_path: Path, capsys, monkeypatch, benchmarks) -> None:
    """senseexpo-train-rl refuses --maps naming the test floor, and a data root with no training floor, before writing anything."""
    out = tmp_path / "run"
    fast = ["--out", str(out), "--timesteps", "8", "--predictor", "smoothing", "--no-progress"]
    if form != "partial-root":
        status = run_cli(train_rl_main, [*fast, "--maps", str(form_path(data_root, form))])
        assert_refused(capsys, status, "--maps: refusing test floors", f"KTH test floor '{FLOOR}'")
    else:
        monkeypatch.setenv("SENSEEXPO_DATA", str(roots["only-test"]))
        for maps in ("kth-train", "mixed"):
            status = run_cli(train_rl_main, [*fast, "--maps", maps])
            assert_refused(capsys, status, f"training_maps = '{maps}': no KTH XML training floor")
    assert not out.exists()


def attempt_map_pool(form: str, data_root: Path, roots: dict[str, Path], tmp_path: Path, capsys, monkeypatch, benchmarks) -> None:
    """rl/map_pool: the kth-train pool holds only training floors, and refuses a test floor slipped into its listing."""
    if form != "partial-root":
        monkeypatch.setattr(loaders, "kth_xml_training_floors", lambda root=None: [form_path(data_root, form)])
        for training_maps in ("kth-train", "mixed"):
            with pytest.raises(ConfigError, match=f"training_maps = '{training_maps}': refusing test floors.*'{FLOOR}'"):
                MapPool(training_maps, {"predictor": "none"})
        return
    for name in ("no-grids", "some-grids"):
        (pool,) = training_map_groups("kth-train", str(roots[name]))
        assert sorted(Path(entry["map_path"]).name for entry in pool) == sorted(p.name for p in kth_xml_training_floors(roots[name]))
        assert len(pool) == 2 and not any(is_test_floor(entry["map_path"]) for entry in pool), name
    with pytest.raises(ConfigError, match="no KTH XML training floor"):
        training_map_groups("mixed", str(roots["only-test"]))


def refused_by_tuning_script(main: Callable[[list[str]], int], form: str, data_root: Path, roots: dict[str, Path], out: Path,
                             monkeypatch) -> None:
    """A tuning script's ``main`` refuses the test floor slipped into its listing, and a data root with no training floor."""
    if form != "partial-root":
        monkeypatch.setattr(sys.modules["tuning_common"], "kth_xml_training_floors", lambda root=None: [form_path(data_root, form)])
        with pytest.raises(ConfigError, match=f"tuning maps: refusing test floors.*'{FLOOR}'"):
            main(["--floors", "1", "--procedural", "0", "--out", str(out)])
    else:
        with pytest.raises(ConfigError, match="tuning maps: no KTH XML training floor"):
            main(["--data-root", str(roots["only-test"]), "--floors", "2", "--procedural", "0", "--out", str(out)])
    assert not out.exists()


def attempt_tune_senseexpo(form: str, data_root: Path, roots: dict[str, Path], tmp_path: Path, capsys, monkeypatch, benchmarks) -> None:
    """benchmarks/tune_senseexpo.py tunes on training floors only, whatever the data root holds."""
    tune, _ = benchmarks
    refused_by_tuning_script(tune.main, form, data_root, roots, tmp_path / "tune", monkeypatch)
    if form == "partial-root":
        for name in ("no-grids", "some-grids"):
            maps = tune.training_maps(8, 0, 0, str(roots[name]))
            assert sorted(m.name for m in maps) == sorted(p.stem for p in kth_xml_training_floors(roots[name])) and len(maps) == 2


def attempt_tune_tour(form: str, data_root: Path, roots: dict[str, Path], tmp_path: Path, capsys, monkeypatch, benchmarks) -> None:
    """benchmarks/tune_tour.py (through tuning_common.training_maps) tunes on training floors only."""
    _, tour = benchmarks
    refused_by_tuning_script(tour.main, form, data_root, roots, tmp_path / "tour", monkeypatch)


ENTRY_POINTS: dict[str, Callable[..., None]] = {
    "senseexpo-dataset": attempt_dataset,
    "split_maps": attempt_split_maps,
    "senseexpo-train": attempt_train,
    "senseexpo-calibrate": attempt_calibrate,
    "senseexpo-eval-predictor --fit-data": attempt_eval_fit_data,
    "fit_predictor_temperature": attempt_fit_temperature,
    "senseexpo-train-rl": attempt_train_rl,
    "rl/map_pool.py": attempt_map_pool,
    "benchmarks/tune_senseexpo.py": attempt_tune_senseexpo,
    "benchmarks/tune_tour.py": attempt_tune_tour,
}


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
def test_each_entry_point_refuses_a_kth_test_floor(entry, form, data_root, partial_roots, benchmarks, tmp_path, capsys, monkeypatch):
    ENTRY_POINTS[entry](form, data_root, partial_roots, tmp_path, capsys, monkeypatch, benchmarks)


# --------------------------------------------------------------------------- the splits module itself


def test_the_fixed_list_is_the_kth_grids_test_set(data_root):
    assert len(KTH_TEST_FLOORS) == 11
    assert {p.name for p in list_collection("kth", data_root)} == set(KTH_TEST_FLOORS)
    assert sorted(p.stem for p in list_collection("kth-xml", data_root) if is_test_floor(p)) == sorted(KTH_TEST_FLOORS)
    assert len(kth_xml_training_floors(data_root)) == 149


@pytest.mark.parametrize("form", ["folder", "occ_map.npy", "xml"])
def test_floor_id_names_the_floor_from_every_path_form(data_root, form):
    path = form_path(data_root, form)
    assert floor_id(path) == floor_name(path) == FLOOR
    assert which_test_set(path) == ("KTH test floor", FLOOR)
    assert floor_id(Path("/nowhere") / FLOOR) == FLOOR  # a path that does not exist here (a manifest's) still names it
    assert floor_id(Path("/nowhere") / FLOOR / "occ_map.npy") == FLOOR


def test_floor_id_of_the_other_forms(data_root):
    grid = data_root / "kth" / "grids" / "50010535_PLAN1"
    assert floor_id(grid / "valid_space.npy") == floor_id(grid / "50010535_PLAN1_visualization.png") == "50010535_PLAN1"
    assert floor_id(data_root / "mrpb" / "10cm" / "office01add" / "map.yaml") == "office01add"
    assert floor_id(data_root / "kth" / "xml" / "A0043018" / "0510040941_A-40.1-805.xml") == "0510040941_A-40.1-805"
    assert floor_id("x/0510040941_A-40.1-805") == "0510040941_A-40.1-805"  # a folder name's dot is not a suffix
    assert all(floor_id(Path("/g/floor") / name) == "floor" for name in ROLE_FILE_NAMES)
    assert not is_test_floor(data_root / "kth" / "xml" / "A0043022" / "50052755.xml")  # same building, not a test floor
    assert not is_test_floor(data_root / "kth" / "xml" / "A0043034" / "50010536_PLAN4.xml")


def test_every_houseexpo_house_is_a_test_house_by_id(data_root):
    houses = list_collection("houseexpo", data_root) + list_collection("houseexpo-json", data_root)
    assert len(houses) == 74
    assert all(which_test_set(p)[0] == "HouseExpo test house" for p in houses)
    assert which_test_set("/elsewhere/00922f91aa09dbdda3a74489ea0e21eb.png") == ("HouseExpo test house", "00922f91aa09dbdda3a74489ea0e21eb")
    with pytest.raises(ConfigError, match="HouseExpo test house '0004d52d1aeeb8ae6de39d6bd993e992'"):
        refuse_test_maps([data_root / "houseexpo" / "json" / "0004d52d1aeeb8ae6de39d6bd993e992.json"], "training")


def test_a_renamed_copy_is_known_by_the_id_it_states(data_root, tmp_path):
    xml = tmp_path / "my_floor.xml"
    shutil.copyfile(data_root / FLOOR_XML, xml)
    house = tmp_path / "my_house.json"
    shutil.copyfile(data_root / "houseexpo" / "json" / "0a1b29dba355df2ab02630133187bfab.json", house)
    assert floor_id(xml) == "my_floor" and FLOOR in floor_ids(xml)
    with pytest.raises(ConfigError, match=rf"my_floor.xml \(KTH test floor '{FLOOR}'\)"):
        refuse_test_maps([xml], "training")
    assert which_test_set(house) == ("HouseExpo test house", "0a1b29dba355df2ab02630133187bfab")


def test_the_guard_does_not_depend_on_the_data_root(data_root, partial_roots, monkeypatch):
    for root in (*partial_roots.values(), None):
        assert kth_test_floor_ids(root) >= KTH_TEST_FLOORS
    monkeypatch.setenv("SENSEEXPO_DATA", "/no/such/folder")  # no data root at all: the fixed list still guards
    assert kth_test_floor_ids() == KTH_TEST_FLOORS
    with pytest.raises(ConfigError, match="refusing test floors"):
        refuse_test_maps([Path("/no/such/folder") / FLOOR / "occ_map.npy"], "training")
    assert without_test_floors([FLOOR, "50052755", "occ_map"]) == [Path("50052755"), Path("occ_map")]


def test_an_extra_grid_folder_of_a_data_root_counts_as_a_test_floor(data_root, tmp_path):
    root = tmp_path / "root"
    _link(data_root / "kth" / "grids" / "50052750", root / "kth" / "grids" / "0510034693")  # a training floor's name under kth/grids
    _link(data_root / "kth" / "xml" / "A0043001" / "0510034693.xml", root / "kth" / "xml" / "A0043001" / "0510034693.xml")
    _link(data_root / "kth" / "xml" / "A0043001" / "0510034692_Layout1.xml", root / "kth" / "xml" / "A0043001" / "0510034692_Layout1.xml")
    assert kth_test_floor_ids(root) == KTH_TEST_FLOORS | {"0510034693"}
    assert [p.stem for p in kth_xml_training_floors(root)] == ["0510034692_Layout1"]


# --------------------------------------------------------------------------- the dataset guard's manifest rules


def test_a_dataset_of_training_floors_passes_the_guard(data_root, tmp_path):
    floors = kth_xml_training_floors(data_root)[:3]
    manifest = refuse_test_floors(recorded_dataset(tmp_path / "good", floors, split="train"))
    assert manifest["floors"] == [p.stem for p in floors]


def test_a_dataset_without_a_floor_list_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="has no floor list .*refusing it for training"):
        refuse_test_floors(make_dataset(tmp_path / "none", None, None, split="train"))
    with pytest.raises(ConfigError, match="has no floor list"):
        refuse_test_floors(make_dataset(tmp_path / "empty", [], [], split="train"))
    assert run_cli(train_main, ["--data", str(tmp_path / "none"), "--out", str(tmp_path / "m.pt"), "--steps", "1"]) == 2
    assert not (tmp_path / "m.pt").exists()


def test_floors_named_only_by_a_file_role_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="names floors only by a file role \\(occ_map\\)"):
        refuse_test_floors(make_dataset(tmp_path / "legacy", ["occ_map"], None))
    with pytest.raises(ConfigError, match="file role"):
        refuse_test_floors(make_dataset(tmp_path / "legacy-path", ["occ_map"], ["occ_map.npy"]))  # a bare file name says no more


def test_test_splits_and_houseexpo_floors_are_refused(data_root, tmp_path):
    house = data_root / "houseexpo" / "png_100px_per_m" / "00922f91aa09dbdda3a74489ea0e21eb.png"
    with pytest.raises(ConfigError, match="drawn from HouseExpo test houses .*00922f91aa09dbdda3a74489ea0e21eb"):
        refuse_test_floors(recorded_dataset(tmp_path / "hx", [house]))
    training = kth_xml_training_floors(data_root)[:1]
    with pytest.raises(ConfigError, match="drawn from HouseExpo test houses \\(split 'houseexpo'"):
        refuse_test_floors(recorded_dataset(tmp_path / "hx-label", training, split="houseexpo"))
    with pytest.raises(ConfigError, match="drawn from KTH test floors \\(split 'test'"):
        refuse_test_floors(recorded_dataset(tmp_path / "test-label", training, split="test"))
    with pytest.raises(MapFormatError, match="field 'floors' must be a list of floor names"):
        refuse_test_floors(make_dataset(tmp_path / "bad", "50052748", None))
