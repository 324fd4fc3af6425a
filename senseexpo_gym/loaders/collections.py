"""Where the real maps live (:func:`data_root`) and the named collections of them.

Collections (paths relative to the data root):

* ``kth``: the MapEx KTH floors, one folder ``kth/grids/<id>/`` each (the exploration test floors;
  which floors are test floors is fixed in :mod:`senseexpo_gym.loaders.splits`, not read from here);
* ``kth-xml``: every ``kth/xml/**/*.xml`` floor plan, de-duplicated by identical bytes
  (9 files are filed twice under two building folders; the first path in sorted order is kept);
* ``houseexpo``: the ``houseexpo/png_100px_per_m/*.png`` renderings; ``houseexpo-json``: ``houseexpo/json/*.json``;
* ``mrpb``: the MRPB worlds at 10 cm (``mrpb/10cm/<name>/map.yaml``, with ``config.txt`` start poses);
  ``mrpb-5cm``: the same worlds mapped at 5 cm (plus ``empty_world``), which share the 10 cm maps'
  world frame; :func:`load_collection` gives them the start poses of their 10 cm twin. They are
  two collections, not one, because they are the same buildings twice.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from senseexpo_gym.core.grid import OccupancyGrid
from senseexpo_gym.errors import ConfigError, MapNotFoundError
from senseexpo_gym.loaders.splits import without_test_floors

DATA_ENV_VAR = "SENSEEXPO_DATA"
_REPO_ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class MapCollection:
    """A named set of map files under the data root: ``folder/pattern``, optionally one entry per matching file's folder."""

    name: str
    description: str
    folder: str
    pattern: str
    entry_is_folder: bool = False
    dedupe_identical_bytes: bool = False
    start_poses_twin_folder: str | None = None  # where a same-named folder holds this map's config.txt


COLLECTIONS: dict[str, MapCollection] = {
    c.name: c
    for c in (
        MapCollection(
            "kth", "KTH floors rasterised by MapEx (exploration test floors)", "kth/grids", "*/occ_map.npy", entry_is_folder=True
        ),
        MapCollection(
            "kth-xml", "KTH campus XML floor plans, byte-identical duplicates removed", "kth/xml", "**/*.xml", dedupe_identical_bytes=True
        ),
        MapCollection("houseexpo", "HouseExpo floor plans as 100 px/m PNG", "houseexpo/png_100px_per_m", "*.png"),
        MapCollection("houseexpo-json", "HouseExpo floor plans as JSON outlines", "houseexpo/json", "*.json"),
        MapCollection("mrpb", "MRPB 1.0 worlds mapped at 10 cm, with start poses", "mrpb/10cm", "*/map.yaml"),
        MapCollection("mrpb-5cm", "MRPB 1.0 worlds mapped at 5 cm", "mrpb/5cm", "*/map.yaml", start_poses_twin_folder="mrpb/10cm"),
    )
}


def data_root(path: str | os.PathLike | None = None) -> Path:
    """The folder holding the real maps: ``path``, else ``$SENSEEXPO_DATA``, else ``../shared/maps`` from the cwd or the repo."""
    if path is not None:
        root = Path(path).expanduser()
        if not root.is_dir():
            raise MapNotFoundError(f"data root {root} is not a folder")
        return root.resolve()
    env = os.environ.get(DATA_ENV_VAR)
    if env:
        root = Path(env).expanduser()
        if not root.is_dir():
            raise MapNotFoundError(f"{DATA_ENV_VAR}={env} is not a folder")
        return root.resolve()
    candidates = [Path.cwd().parent / "shared" / "maps", _REPO_ROOT.parent / "shared" / "maps"]
    for candidate in candidates:
        if candidate.is_dir():
            return candidate.resolve()
    raise MapNotFoundError(
        f"no map data found (looked in {', '.join(str(c) for c in candidates)}); "
        f"set {DATA_ENV_VAR} to the folder holding kth/, houseexpo/ and mrpb/"
    )


def _collection(name: str) -> MapCollection:
    if name not in COLLECTIONS:
        raise ConfigError(f"unknown map collection {name!r}; known: {', '.join(COLLECTIONS)}")
    return COLLECTIONS[name]


def _without_identical_bytes(paths: list[Path]) -> list[Path]:
    """Keep the first of every group of byte-identical files (``paths`` sorted beforehand)."""
    seen: set[str] = set()
    kept = []
    for path in paths:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        if digest not in seen:
            seen.add(digest)
            kept.append(path)
    return kept


def list_collection(name: str, root: str | os.PathLike | None = None) -> list[Path]:
    """The sorted paths of a named collection (files, or folders for ``kth``), ready for :func:`load_map`."""
    collection = _collection(name)
    folder = data_root(root) / collection.folder
    if not folder.is_dir():
        raise MapNotFoundError(f"collection {name!r}: folder {folder} not found under the data root")
    matches = sorted(folder.glob(collection.pattern))
    paths = sorted({m.parent for m in matches}) if collection.entry_is_folder else [m for m in matches if m.is_file()]
    if collection.dedupe_identical_bytes:
        paths = _without_identical_bytes(paths)
    if not paths:
        raise MapNotFoundError(f"collection {name!r}: no {collection.pattern} under {folder}")
    return paths


def load_collection_map(
    name: str, path: str | os.PathLike, root: str | os.PathLike | None = None, resolution_m: float | None = 0.1, **options
) -> OccupancyGrid:
    """Load one path listed by :func:`list_collection` with the collection's options (the 5 cm MRPB maps get their start poses).

    Extra ``options`` go to :func:`senseexpo_gym.loaders.load_map`.
    """
    from senseexpo_gym.loaders import load_map

    collection = _collection(name)
    path = Path(path)
    if collection.start_poses_twin_folder is not None:
        twin_config = data_root(root) / collection.start_poses_twin_folder / path.parent.name / "config.txt"
        if twin_config.is_file():
            options["start_poses_file"] = twin_config
    return load_map(path, resolution_m=resolution_m, **options)


def load_collection(name: str, root: str | os.PathLike | None = None, resolution_m: float | None = 0.1) -> Iterator[OccupancyGrid]:
    """Load every map of a named collection, one at a time, at ``resolution_m``."""
    base = data_root(root)
    for path in list_collection(name, base):
        yield load_collection_map(name, path, base, resolution_m)


def kth_xml_training_floors(root: str | os.PathLike | None = None) -> list[Path]:
    """The ``kth-xml`` floors a predictor may train on: every one that is no test floor (:mod:`senseexpo_gym.loaders.splits`).

    The test floors are the fixed :data:`~senseexpo_gym.loaders.splits.KTH_TEST_FLOORS` (plus any other
    ``kth/grids`` folder of this data root), so a data root without ``kth/grids`` leaves them out too.
    """
    base = data_root(root)
    return without_test_floors(list_collection("kth-xml", base), base)
