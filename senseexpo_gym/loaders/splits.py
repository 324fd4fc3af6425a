"""The test splits in one place, and the one guard every entry point that trains, tunes or calibrates calls.

* KTH: the 11 floors MapEx explores at test time (:data:`KTH_TEST_FLOORS`, the ``kth/grids/<id>``
  folders of the data README). The list is fixed here, so a data root lacking ``kth/grids`` (or
  holding only some of its folders) still keeps those floors out of training; a ``kth/grids``
  folder beyond the list also counts as a test floor (:func:`kth_test_floor_ids`), never fewer.
* HouseExpo: every house is a test house (the data README: HouseExpo is used only for cross-domain
  tests, models are trained on KTH alone). A house is known by its SUNCG house id, 32 lowercase hex
  digits (:data:`HOUSEEXPO_HOUSE_ID`), a rule that does not depend on which files exist.

A floor is identified by id from its path (:func:`floor_id`): a KTH grid folder's name (also for
``.../<id>/occ_map.npy``), an XML or JSON file's stem, never a file stem such as ``occ_map`` that
names a file's role. For an existing KTH XML file its ``FloorName`` attribute, and for a HouseExpo
JSON file its ``id`` field, count too (:func:`floor_ids`), so a renamed copy is still recognised.
:func:`refuse_test_maps` raises a :class:`~senseexpo_gym.errors.ConfigError` naming the path and the
id when any map given is a test floor.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable
from pathlib import Path

from senseexpo_gym.errors import ConfigError, SenseExpoError

#: The 11 KTH test floors (MapEx's test set, the folders under ``kth/grids/``), by floor id.
KTH_TEST_FLOORS: frozenset[str] = frozenset({
    "50010535_PLAN1", "50010535_PLAN2", "50010536_PLAN3", "50015847", "50037764_PLAN1", "50052748",
    "50052750", "50052751", "50052752", "50052753", "50052754",
})
#: A HouseExpo house id (a SUNCG house id): every HouseExpo house is a (cross-domain) test house.
HOUSEEXPO_HOUSE_ID = re.compile(r"[0-9a-f]{32}")
#: File names that say what a file holds, not which floor: the floor is the folder holding them.
ROLE_FILE_NAMES: frozenset[str] = frozenset({"occ_map.npy", "valid_space.npy", "map.yaml", "map.yml", "map.pgm", "config.txt"})
#: Stems of :data:`ROLE_FILE_NAMES`: a dataset manifest naming a floor by one of these cannot say which floor it was.
ROLE_STEMS: frozenset[str] = frozenset(Path(name).stem for name in ROLE_FILE_NAMES)
#: Suffixes of map files whose stem is the floor id (a folder name may hold a dot, so it is never split).
MAP_SUFFIXES: frozenset[str] = frozenset({".xml", ".json", ".png", ".pgm", ".npy", ".npz", ".yaml", ".yml"})
#: The MapEx preview next to a KTH grid (``<id>_visualization.png``).
_PREVIEW_SUFFIX = "_visualization"
_XML_FLOOR_NAME = re.compile(rb"<floor\b[^>]*\bFloorName\s*=\s*\"([^\"]*)\"")

KTH_TEST = "KTH test floor"
HOUSEEXPO_TEST = "HouseExpo test house"


def floor_id(path: str | os.PathLike) -> str:
    """The floor id a path names: the folder for a grid folder or a role file (``occ_map.npy``), else the file stem."""
    path = Path(path)
    if path.is_dir():
        name = path.name
    elif path.name.lower() in ROLE_FILE_NAMES:
        name = path.parent.name
    elif path.suffix.lower() in MAP_SUFFIXES:
        name = path.stem
    else:
        name = path.name
    if name.endswith(_PREVIEW_SUFFIX) and path.suffix.lower() == ".png":
        name = name[: -len(_PREVIEW_SUFFIX)]
    return name


def _content_floor_id(path: Path) -> str | None:
    """The id a map file states itself (a KTH XML's ``FloorName``, a HouseExpo JSON's ``id``), or None."""
    try:
        if path.suffix.lower() == ".xml" and path.is_file():
            with path.open("rb") as stream:
                match = _XML_FLOOR_NAME.search(stream.read(4096))
            return match.group(1).decode("utf-8", "replace") if match else None
        if path.suffix.lower() == ".json" and path.is_file():
            value = json.loads(path.read_text()).get("id")
            return value if isinstance(value, str) else None
    except (OSError, ValueError, AttributeError):  # unreadable or not the format: the loader says so when it is used
        return None
    return None


def floor_ids(path: str | os.PathLike) -> set[str]:
    """Every id a map path is known by: :func:`floor_id`, plus the id an existing KTH XML / HouseExpo JSON file states."""
    ids = {floor_id(path)}
    stated = _content_floor_id(Path(path))
    if stated:
        ids.add(stated)
    return ids


def kth_test_floor_ids(root: str | os.PathLike | None = None) -> frozenset[str]:
    """:data:`KTH_TEST_FLOORS`, plus any other ``kth/grids/<id>`` folder of the data root ``root`` (given or found)."""
    from senseexpo_gym.loaders.collections import data_root

    try:
        grids = data_root(root) / "kth" / "grids"
        extra = {p.name for p in grids.iterdir() if (p / "occ_map.npy").is_file()} if grids.is_dir() else set()
    except (SenseExpoError, OSError):  # no data root here: the fixed list still guards
        extra = set()
    return KTH_TEST_FLOORS | frozenset(extra)


def which_test_set_of_id(identifier: str, kth_ids: Iterable[str] = KTH_TEST_FLOORS) -> str | None:
    """Which test set a floor id belongs to (:data:`KTH_TEST` or :data:`HOUSEEXPO_TEST`), or None for a training floor."""
    if identifier.upper() in {i.upper() for i in kth_ids}:
        return KTH_TEST
    if HOUSEEXPO_HOUSE_ID.fullmatch(identifier.lower()):
        return HOUSEEXPO_TEST
    return None


def _which(path: Path, kth_ids: Iterable[str]) -> tuple[str, str] | None:
    """(test set, id) of the first of ``path``'s ids that is a test floor among ``kth_ids`` (or a HouseExpo id), else None."""
    for identifier in sorted(floor_ids(path)):
        held_out = which_test_set_of_id(identifier, kth_ids)
        if held_out is not None:
            return held_out, identifier
    return None


def which_test_set(path: str | os.PathLike, root: str | os.PathLike | None = None) -> tuple[str, str] | None:
    """(test set, id) when the map at ``path`` is a test floor by any of its :func:`floor_ids`, else None."""
    return _which(Path(path), kth_test_floor_ids(root))


def is_test_floor(path: str | os.PathLike, root: str | os.PathLike | None = None) -> bool:
    """True when the map at ``path`` is a KTH test floor or a HouseExpo house (see the module docstring)."""
    return which_test_set(path, root) is not None


def without_test_floors(maps: Iterable[str | os.PathLike], root: str | os.PathLike | None = None) -> list[Path]:
    """The paths of ``maps`` that are no test floor (in their order): what a training split may draw from."""
    kth_ids = kth_test_floor_ids(root)
    return [Path(p) for p in maps if _which(Path(p), kth_ids) is None]


def refuse_test_maps(maps: Iterable[str | os.PathLike], purpose: str, root: str | os.PathLike | None = None) -> list[Path]:
    """``maps`` as paths, or a :class:`ConfigError` naming every test floor among them (a floor trained on is no test)."""
    paths = [Path(p) for p in maps]
    kth_ids = kth_test_floor_ids(root)
    leaked = [f"{path} ({found[0]} {found[1]!r})" for path in paths if (found := _which(path, kth_ids)) is not None]
    if leaked:
        shown = "; ".join(leaked[:5]) + (f"; and {len(leaked) - 5} more" if len(leaked) > 5 else "")
        raise ConfigError(f"{purpose}: refusing test floors: {shown}. KTH test floors (senseexpo_gym.loaders.splits.KTH_TEST_FLOORS) "
                          "and HouseExpo houses are for evaluation only; train, tune and calibrate on the KTH XML training floors "
                          "(senseexpo_gym.loaders.kth_xml_training_floors)")
    return paths


__all__ = [
    "HOUSEEXPO_HOUSE_ID",
    "HOUSEEXPO_TEST",
    "KTH_TEST",
    "KTH_TEST_FLOORS",
    "ROLE_FILE_NAMES",
    "ROLE_STEMS",
    "floor_id",
    "floor_ids",
    "is_test_floor",
    "kth_test_floor_ids",
    "refuse_test_maps",
    "which_test_set",
    "which_test_set_of_id",
    "without_test_floors",
]
