"""Local-map training / test samples for the predictors, generated with the library's own simulator.

Following the paper (Sec. Model Training, after the KTH collection procedure): a robot is driven
through real floors from random start poses by a simple exploring driver (it keeps heading to
a random cell of a randomly chosen frontier region) and, at random time steps, one sample is
recorded. The driver (:class:`FrontierSampleDriver`) is an ordinary policy: it reads only the
env's ``info["planner_view"]`` and answers with goal actions; the labels are cut from the env's
public ground truth ``grid``.

* ``window``: the (3, S, S) binary observed window around the robot (free / uncertain /
  obstacle, as :func:`~senseexpo_gym.core.belief.encode_window_into` encodes the predictor
  input; 0.1 m cells);
* ``label``: the (S, S) ground-truth occupancy of the same window, 1 = not free (wall,
  unknown or off the map), 0 = free.

Splits (:data:`SPLITS`): ``train`` = the KTH XML floors that are not test floors
(:func:`~senseexpo_gym.loaders.kth_xml_training_floors`; the test floors are fixed in
:mod:`senseexpo_gym.loaders.splits`), ``test`` = the KTH test floors under ``kth/grids/``,
``houseexpo`` = the HouseExpo PNGs (cross-domain test). Floors are recorded by id
(:func:`floor_name`); :func:`refuse_test_floors` is the guard training, validation and
temperature fitting call on a dataset.

Storage (outside the repository; default ``~/.cache/senseexpo_gym/datasets/<name>/``, or
``$SENSEEXPO_DATASETS/<name>/``): shards ``shard_00000.npz`` holding ``np.packbits`` of the
windows (N, 3, S, S/8) and labels (N, S, S/8) along the last axis, plus per-sample ``floor``
indices and ``centre_rc``; every shard and ``manifest.json`` (counts, floors, seed,
resolution, window size, generation speed) is written atomically. Same seed, same maps, same
arguments: byte-identical shards.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from senseexpo_gym.atomic import atomic_write, atomic_write_bytes
from senseexpo_gym.core.belief import encode_window_into
from senseexpo_gym.core.frontiers import frontier_regions
from senseexpo_gym.core.grid import OccupancyGrid
from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.errors import ConfigError, MapFormatError, MapNotFoundError
from senseexpo_gym.loaders.splits import (
    HOUSEEXPO_TEST,
    KTH_TEST,
    KTH_TEST_FLOORS,  # re-exported: research.dataset.KTH_TEST_FLOORS predates loaders.splits
    ROLE_STEMS,
    floor_id,
    floor_ids,
    kth_test_floor_ids,
    refuse_test_maps,
    which_test_set_of_id,
)
from senseexpo_gym.predictors.oracle import ground_truth_window

DATASET_FORMAT = "senseexpo_gym.predictor_dataset"
DATASET_FORMAT_VERSION = 1
MANIFEST_NAME = "manifest.json"
DATASETS_ENV_VAR = "SENSEEXPO_DATASETS"
SPLITS = ("train", "test", "houseexpo")
RESOLUTION_M = 0.1


@dataclass(frozen=True)
class DriverConfig:
    """How the exploring driver behaves and when it records samples.

    Attributes:
        record_probability: chance that a step (after the first) records a sample.
        samples_per_episode: an episode ends once it recorded this many samples ...
        max_steps_per_episode: ... or after this many steps.
        goal_patience_steps: a new frontier goal is drawn after this many steps on one goal
            (also when the goal is reached or unreachable).
        min_frontier_cells: frontier regions smaller than this are not chosen as goals.
    """

    record_probability: float = 0.3
    samples_per_episode: int = 24
    max_steps_per_episode: int = 200
    goal_patience_steps: int = 25
    min_frontier_cells: int = 4

    def __post_init__(self) -> None:
        if not 0.0 < self.record_probability <= 1.0:
            raise ConfigError(f"DriverConfig.record_probability must be in (0, 1], got {self.record_probability!r}")
        for name in ("samples_per_episode", "max_steps_per_episode", "goal_patience_steps", "min_frontier_cells"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ConfigError(f"DriverConfig.{name} must be an int >= 1, got {getattr(self, name)!r}")


def require_int_at_least(name: str, value: object, minimum: int = 1) -> None:
    """Raise a :class:`ConfigError` naming ``name`` unless ``value`` is an int (not a bool) >= ``minimum``."""
    if not (isinstance(value, int) and not isinstance(value, bool) and value >= minimum):
        raise ConfigError(f"{name} must be an int >= {minimum}, got {value!r}")


def fresh_output_folder(out_dir: str | os.PathLike, stale_pattern: str) -> Path:
    """Create ``out_dir`` if needed and delete the files of an earlier dataset there (``stale_pattern``, e.g. ``shard_*.npz``)."""
    out = Path(out_dir).expanduser()
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(stale_pattern):
        stale.unlink()
    return out


def default_dataset_dir(name: str) -> Path:
    """``$SENSEEXPO_DATASETS/<name>`` if that variable is set, else ``~/.cache/senseexpo_gym/datasets/<name>``."""
    base = os.environ.get(DATASETS_ENV_VAR)
    root = Path(base).expanduser() if base else Path.home() / ".cache" / "senseexpo_gym" / "datasets"
    return root / name


def split_maps(split: str, root: str | os.PathLike | None = None) -> list[Path]:
    """The map paths a split draws from (train: KTH XML training floors; test: KTH test floors; houseexpo: HouseExpo PNGs)."""
    from senseexpo_gym.loaders import kth_xml_training_floors, list_collection
    from senseexpo_gym.loaders.collections import data_root

    if split == "train":
        floors = refuse_test_maps(kth_xml_training_floors(root), "split 'train'", root)
        if not floors:
            raise ConfigError(f"split 'train': no KTH XML training floor under {data_root(root) / 'kth' / 'xml'} "
                              "(every floor there is a test floor)")
        return floors
    if split == "test":
        return list_collection("kth", root)
    if split == "houseexpo":
        return list_collection("houseexpo", root)
    raise ConfigError(f"unknown dataset split {split!r}; known: {', '.join(SPLITS)}")


#: Splits whose floors are test floors: a dataset labelled with one is never trained, validated or calibrated on.
TEST_SPLITS = ("test", "houseexpo")
#: Manifest fields that list the floors a dataset was drawn from (names, paths, the floors that gave samples).
FLOOR_LIST_FIELDS = ("floors", "floor_paths", "floors_used")


def _manifest_floor_lists(manifest: dict[str, Any], data_dir: str | os.PathLike) -> dict[str, list[str]]:
    """The manifest's floor lists by field (absent ones left out); a :class:`MapFormatError` naming a field that is no list of strings."""
    lists = {}
    for field in FLOOR_LIST_FIELDS:
        value = manifest.get(field)
        if value is None:
            continue
        if not (isinstance(value, list) and all(isinstance(entry, str) for entry in value)):
            raise MapFormatError(f"dataset {data_dir}: {MANIFEST_NAME} field {field!r} must be a list of floor names, got {value!r:.80}")
        lists[field] = value
    return lists


def refuse_test_floors(data_dir: str | os.PathLike, purpose: str = "training", root: str | os.PathLike | None = None) -> dict[str, Any]:
    """The manifest of ``data_dir``, or a :class:`ConfigError` when it may hold test floors (a test figure would be optimistic).

    Refused: a manifest whose split is a test split (:data:`TEST_SPLITS`); one listing a KTH test
    floor or a HouseExpo house, by name or by path (:func:`senseexpo_gym.loaders.splits.floor_ids`,
    so ``.../50052748/occ_map.npy`` is floor ``50052748``); one without a floor list; and one whose
    floors are named only by a file role (``occ_map``), which says nothing of which floors they were.
    """
    manifest = read_manifest(data_dir)
    lists = _manifest_floor_lists(manifest, data_dir)
    refusal = f"refusing it for {purpose}: generate one with 'senseexpo-dataset --split train'"
    if not (lists.get("floors") or lists.get("floor_paths")):
        raise ConfigError(f"dataset {data_dir}: {MANIFEST_NAME} has no floor list ('floors' / 'floor_paths'), so nothing shows it holds "
                          f"no test floor; {refusal}")
    split = manifest.get("split")
    kth_ids = kth_test_floor_ids(root)
    found: dict[str, set[str]] = {}
    for entry in dict.fromkeys(e for entries in lists.values() for e in entries):
        for identifier in floor_ids(entry):
            held_out = which_test_set_of_id(identifier, kth_ids)
            if held_out is not None:
                found.setdefault(held_out, set()).add(identifier)
    if split == "test":
        found.setdefault(KTH_TEST, set())
    elif split == "houseexpo":
        found.setdefault(HOUSEEXPO_TEST, set())
    if found:
        named = ", ".join(sorted(set().union(*found.values()))) or ", ".join(sorted(set(lists.get("floors") or lists["floor_paths"]))[:11])
        what = " and ".join(f"{kind}s" for kind in (KTH_TEST, HOUSEEXPO_TEST) if kind in found)
        raise ConfigError(f"dataset {data_dir} is drawn from {what} (split {split!r}; floors: {named}); {refusal}")
    paths = lists.get("floor_paths") or []
    names = [floor_id(p) for p in paths] if paths else lists["floors"]
    unnamed = [n or "(empty)" for n in names if not n or n.lower() in ROLE_STEMS]
    if unnamed:
        raise ConfigError(f"dataset {data_dir}: {MANIFEST_NAME} names floors only by a file role ({', '.join(sorted(set(unnamed))[:5])}), "
                          f"not by floor id, so it may hold test floors; {refusal}")
    return manifest


def floor_subset(maps: Sequence[Path], subset: str) -> list[Path]:
    """The ``K/N`` subset of ``maps``: every N-th floor by sorted floor name, starting at the K-th (0-based).

    The N subsets of one split are disjoint and together hold every floor; MapEx-style ensembles
    train one member per subset so the members disagree where the floors they saw differ.
    """
    k_text, slash, n_text = str(subset).partition("/")
    try:
        k, n = int(k_text), int(n_text)
    except ValueError:
        k = n = -1
    if not slash or n < 2 or not 0 <= k < n:
        raise ConfigError(f"floor subset {subset!r} must be K/N with N >= 2 and 0 <= K < N, e.g. 0/3")
    ordered = sorted(maps, key=lambda p: (floor_name(Path(p)), str(p)))
    chosen = [Path(p) for i, p in enumerate(ordered) if i % n == k]
    if not chosen:
        raise ConfigError(f"floor subset {subset} of {len(ordered)} floors is empty")
    return chosen


def floor_name(path: Path) -> str:
    """The floor's id as the test-split rule compares it (:func:`senseexpo_gym.loaders.splits.floor_id`: never ``occ_map``)."""
    return floor_id(path)


class FrontierSampleDriver:
    """The exploring driver as an ordinary policy: reads only ``info["planner_view"]`` and answers with a goal action.

    It keeps heading to one randomly chosen cell of a random frontier region of the observed
    map, and draws a new one when the goal was reached, reported unreachable, or held for
    ``goal_patience_steps`` steps. Its random generator is the one the sample recorder draws
    from, so one seed fixes both the trajectory and which steps are recorded.
    """

    def __init__(self, config: DriverConfig) -> None:
        self.config = config
        self.rng = np.random.default_rng(0)  # replaced by the episode's generator at every reset()
        self.action: np.ndarray | None = None
        self.steps_on_goal = 0

    def reset(self, rng: np.random.Generator) -> None:
        """Forget the goal of the last episode and draw the next goals from ``rng``."""
        self.rng = rng
        self.action = None
        self.steps_on_goal = 0

    def act(self, info: Mapping[str, Any]) -> np.ndarray | None:
        """The env action for this step (``info`` of the last reset or step), or None when no frontier is left."""
        view: PlannerView = info["planner_view"]
        goal_done = info["goal_reached"] or info["goal_unreachable"] or self.steps_on_goal >= self.config.goal_patience_steps
        if self.action is None or goal_done:
            self.action = self.frontier_goal(view)
            self.steps_on_goal = 0
            if self.action is None:
                return None
        self.steps_on_goal += 1
        return self.action

    def frontier_goal(self, view: PlannerView) -> np.ndarray | None:
        """The action for a random cell of a random frontier region of the observed map (None when there is none)."""
        regions = frontier_regions(view.observed, min_size_cells=self.config.min_frontier_cells)
        if regions.count == 0:
            return None
        members = regions.members_rc(int(self.rng.integers(regions.count)))
        row, col = members[int(self.rng.integers(len(members)))]  # a frontier cell itself: the centroid may lie in a wall
        return view.action_for_cell(float(row), float(col))


class FloorSimulator:
    """One floor's exploration env, reused across episodes (loading a floor is the slow part), driven by a :class:`FrontierSampleDriver`.

    The driver sees only the planner view; the labels come from the env's public ground truth
    (``env.unwrapped.grid``), which the driver never reads.
    """

    def __init__(self, path: Path, window_cells: int, driver: DriverConfig) -> None:
        from senseexpo_gym.envs.exploration_env import ExplorationEnv

        self.path = path
        self.driver = driver
        self.policy = FrontierSampleDriver(driver)
        self.env = ExplorationEnv(
            map_source="file", map_path=str(path), predictor="none", window_cells=window_cells,
            start_mode="random", resolution_m=RESOLUTION_M, predict_every_steps=10**9,
            max_steps=driver.max_steps_per_episode + 1,
        )
        _, info = self.env.reset(seed=0)  # loads the floor now, so a floor the library rejects fails here, before any sample
        self.view: PlannerView = info["planner_view"]

    @property
    def grid(self) -> OccupancyGrid:
        """The floor's ground truth (the env's public ``grid``): what labels are cut from."""
        return self.env.unwrapped.grid

    def drive(self, seed: int, rng: np.random.Generator, include_start: bool = False) -> Iterator[tuple[int, int]]:
        """Run one exploring episode (reset with ``seed``), yielding the robot cell after every step (and first the start cell)."""
        _, info = self.env.reset(seed=seed)
        self.view = info["planner_view"]
        self.policy.reset(rng)
        if include_start:
            yield self.view.robot_cell
        for _ in range(self.driver.max_steps_per_episode):
            action = self.policy.act(info)
            if action is None:
                return
            _, _, terminated, truncated, info = self.env.step(action)
            self.view = info["planner_view"]
            yield self.view.robot_cell
            if terminated or truncated:
                return

    @property
    def observed(self) -> np.ndarray:
        """The episode's observed map so far (uint8 codes, read-only view)."""
        return self.view.observed

    def episode(self, seed: int, rng: np.random.Generator, window_buf: np.ndarray, label_buf: np.ndarray) -> Iterator[tuple[int, int]]:
        """Run one exploring episode; at each recorded step fill the buffers and yield the robot cell."""
        recorded = 0
        for centre in self.drive(seed, rng):
            if rng.random() < self.driver.record_probability:
                encode_window_into(self.view.observed, centre, window_buf)
                ground_truth_window(self.grid.cells, centre, label_buf.shape[0], out=label_buf)
                yield centre
                recorded += 1
                if recorded >= self.driver.samples_per_episode:
                    return


def pack_samples(windows: np.ndarray, labels: np.ndarray) -> dict[str, np.ndarray]:
    """Bit-pack binary (N, 3, S, S) windows and (N, S, S) labels along their last axis."""
    return {"windows_bits": np.packbits(windows.astype(bool), axis=-1), "labels_bits": np.packbits(labels.astype(bool), axis=-1)}


def unpack_samples(windows_bits: np.ndarray, labels_bits: np.ndarray, window_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`pack_samples`: float32 (N, 3, S, S) windows and (N, S, S) labels in {0, 1}."""
    windows = np.unpackbits(windows_bits, axis=-1, count=window_cells).astype(np.float32)
    labels = np.unpackbits(labels_bits, axis=-1, count=window_cells).astype(np.float32)
    return windows, labels


def _write_shard(path: Path, windows: np.ndarray, labels: np.ndarray, floors: np.ndarray, centres: np.ndarray) -> None:
    arrays = pack_samples(windows, labels) | {"floor": floors.astype(np.int32), "centre_rc": centres.astype(np.int32)}
    atomic_write(path, lambda stream: np.savez_compressed(stream, **arrays))


def floor_fields(maps: Sequence[Path], sample_counts: Sequence[int]) -> dict[str, Any]:
    """The manifest's floor fields: ids (:func:`floor_name`), paths, samples per floor, the floors that gave samples."""
    return {
        "floors": [floor_name(Path(p)) for p in maps],
        "floor_paths": [str(p) for p in maps],
        "floor_sample_counts": [int(c) for c in sample_counts],
        "floors_used": [floor_name(Path(p)) for p, c in zip(maps, sample_counts, strict=True) if c > 0],
    }


def write_manifest(out_dir: Path, manifest: dict[str, Any]) -> Path:
    """Write ``manifest.json`` into ``out_dir`` atomically."""
    path = out_dir / MANIFEST_NAME
    return atomic_write_bytes(path, json.dumps(manifest, indent=2).encode())


def generate_dataset(
    maps: Sequence[Path],
    out_dir: str | os.PathLike,
    samples: int,
    seed: int,
    split: str = "custom",
    window_cells: int = 256,
    shard_samples: int = 500,
    driver: DriverConfig = DriverConfig(),
    progress: bool = False,
    floor_subset: str | None = None,
) -> dict[str, Any]:
    """Drive exploring episodes on ``maps`` (a random floor and start per episode) until ``samples`` are stored in ``out_dir``.

    Returns the manifest (also written to ``out_dir/manifest.json``). Deterministic for a seed.
    Shards of an earlier dataset in ``out_dir`` are deleted first. Floors the library cannot
    load (e.g. a KTH plan with a negative scale) are skipped and listed as ``unusable_floors``.
    """
    maps = [Path(p) for p in maps]
    if not maps:
        raise ConfigError("generate_dataset needs at least one map path")
    if split == "train":
        refuse_test_maps(maps, "generate_dataset(split='train')")
    require_int_at_least("samples", samples)
    if not (isinstance(window_cells, int) and window_cells >= 16 and window_cells % 16 == 0):
        raise ConfigError(f"window_cells must be a multiple of 16 (>= 16), got {window_cells!r}")
    require_int_at_least("shard_samples", shard_samples)
    out = fresh_output_folder(out_dir, "shard_*.npz")
    rng = np.random.default_rng(seed)
    simulators: dict[int, FloorSimulator] = {}
    unusable: dict[str, str] = {}
    s = window_cells
    windows = np.zeros((shard_samples, 3, s, s), np.float32)
    labels = np.zeros((shard_samples, s, s), np.uint8)
    floors = np.zeros(shard_samples, np.int32)
    centres = np.zeros((shard_samples, 2), np.int32)
    window_buf, label_buf = np.zeros((3, s, s), np.float32), np.zeros((s, s), np.uint8)
    per_floor = np.zeros(len(maps), np.int64)
    shards: list[dict[str, Any]] = []
    stored, in_shard, episodes = 0, 0, 0
    bar = _progress_bar(samples, f"dataset {split}", progress)
    started = time.perf_counter()
    while stored < samples:
        if len(unusable) == len(maps):
            raise MapFormatError(f"no usable map among {len(maps)}: " + "; ".join(f"{k}: {v}" for k, v in list(unusable.items())[:3]))
        index = int(rng.integers(len(maps)))
        episode_seed = int(rng.integers(2**31))
        if str(maps[index]) in unusable:
            continue
        if index not in simulators:
            try:
                simulators[index] = FloorSimulator(maps[index], window_cells, driver)
            except (ValueError, FileNotFoundError) as exc:  # library map errors: a floor without room for the robot...
                unusable[str(maps[index])] = str(exc)
                continue
        episodes += 1
        for centre in simulators[index].episode(episode_seed, rng, window_buf, label_buf):
            windows[in_shard], labels[in_shard] = window_buf, label_buf
            floors[in_shard], centres[in_shard] = index, centre
            in_shard += 1
            stored += 1
            per_floor[index] += 1
            bar.update(1)
            if in_shard == shard_samples or stored == samples:
                name = f"shard_{len(shards):05d}.npz"
                _write_shard(out / name, windows[:in_shard], labels[:in_shard], floors[:in_shard], centres[:in_shard])
                shards.append({"file": name, "samples": in_shard})
                in_shard = 0
            if stored == samples:
                break
    bar.close()
    elapsed_s = time.perf_counter() - started
    manifest = {
        "format": DATASET_FORMAT,
        "format_version": DATASET_FORMAT_VERSION,
        "split": split,
        "floor_subset": floor_subset,
        "seed": int(seed),
        "samples": stored,
        "window_cells": s,
        "resolution_m": RESOLUTION_M,
        "label": "1 = ground truth not free (wall, unknown, off-map), 0 = free",
        "window_channels": ["free", "uncertain", "obstacle"],
        "shards": shards,
        **floor_fields(maps, per_floor),
        "unusable_floors": unusable,
        "episodes": episodes,
        "driver": {k: getattr(driver, k) for k in driver.__dataclass_fields__},
        "generation_s": round(elapsed_s, 2),
        "samples_per_s": round(stored / max(elapsed_s, 1e-9), 2),
    }
    write_manifest(out, manifest)
    return manifest


def _progress_bar(total: int, description: str, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=description, unit="sample", disable=not enabled, dynamic_ncols=True)


def read_manifest(data_dir: str | os.PathLike, expected_format: str = DATASET_FORMAT, expected_version: int = DATASET_FORMAT_VERSION) -> dict[str, Any]:
    """The manifest of a dataset folder, checked to be of ``expected_format`` / version; a clear error for a missing or foreign folder."""
    folder = Path(data_dir).expanduser()
    if folder.is_file():
        raise MapFormatError(f"dataset {folder} is a file, not a dataset folder (create one with senseexpo-dataset)")
    if not folder.exists():
        raise MapNotFoundError(f"dataset folder {folder} does not exist (create it with senseexpo-dataset)")
    path = folder / MANIFEST_NAME
    if not path.is_file():
        raise MapNotFoundError(f"dataset folder {path.parent} has no {MANIFEST_NAME} (create it with senseexpo-dataset)")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise MapFormatError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != expected_format:
        found = manifest.get("format") if isinstance(manifest, dict) else None
        raise MapFormatError(f"{path}: not a {expected_format!r} dataset manifest (its 'format' is {found!r})")
    if manifest.get("format_version") != expected_version:
        raise MapFormatError(f"{path}: format version {manifest.get('format_version')!r}; this library reads {expected_version}")
    return manifest


def load_split_arrays(data_dir: str | os.PathLike, limit: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """All (or the first ``limit``) samples of a dataset folder, unpacked: float32 windows (N, 3, S, S), labels (N, S, S)."""
    dataset = WindowDataset(data_dir)
    n = len(dataset) if limit is None else min(limit, len(dataset))
    windows, labels = unpack_samples(dataset.windows_bits[:n], dataset.labels_bits[:n], dataset.window_cells)
    return windows, labels


class WindowDataset:
    """A torch-style map dataset over a folder of shards, kept bit-packed in memory (32 KB per 256-cell sample).

    ``dataset[i]`` returns ``(window float32 (3, S, S), label float32 (1, S, S))`` as torch tensors.
    """

    def __init__(self, data_dir: str | os.PathLike) -> None:
        self.data_dir = Path(data_dir).expanduser()
        self.manifest = read_manifest(self.data_dir)
        self.window_cells = int(self.manifest["window_cells"])
        windows, labels = [], []
        for shard in self.manifest["shards"]:
            path = self.data_dir / shard["file"]
            if not path.is_file():
                raise MapNotFoundError(f"dataset {self.data_dir}: shard {shard['file']} listed in the manifest is missing")
            try:
                with np.load(path) as archive:
                    windows.append(archive["windows_bits"])
                    labels.append(archive["labels_bits"])
            except (OSError, KeyError, ValueError) as exc:
                raise MapFormatError(f"dataset shard {path} cannot be read ({type(exc).__name__}: {exc})") from exc
            if len(windows[-1]) != shard["samples"]:
                raise MapFormatError(f"dataset shard {path} holds {len(windows[-1])} samples, the manifest says {shard['samples']}")
        self.windows_bits = np.concatenate(windows) if windows else np.zeros((0, 3, self.window_cells, self.window_cells // 8), np.uint8)
        self.labels_bits = np.concatenate(labels) if labels else np.zeros((0, self.window_cells, self.window_cells // 8), np.uint8)

    def __len__(self) -> int:
        return int(self.windows_bits.shape[0])

    def __getitem__(self, index: int) -> tuple[Any, Any]:
        import torch

        window, label = unpack_samples(self.windows_bits[index : index + 1], self.labels_bits[index : index + 1], self.window_cells)
        return torch.from_numpy(window[0]), torch.from_numpy(label)

    def batch(self, indices: np.ndarray) -> tuple[Any, Any]:
        """The samples at ``indices`` as one (B, 3, S, S) / (B, 1, S, S) tensor pair (faster than a DataLoader here)."""
        import torch

        window, label = unpack_samples(self.windows_bits[indices], self.labels_bits[indices], self.window_cells)
        return torch.from_numpy(window), torch.from_numpy(label[:, None])
