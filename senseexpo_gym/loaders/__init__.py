"""The map-loading front door: :func:`load_map` picks the loader from the path, :func:`save_map` the writer from the extension.

Formats (``map_format=`` forces one, otherwise the path decides):

============== ====================================================== ==========================
format         path                                                   loader
============== ====================================================== ==========================
kth-grid       a folder holding ``occ_map.npy``, or ``occ_map.npy``   :func:`load_kth_grid`
kth-xml        ``.xml``                                               :func:`load_kth_xml`
houseexpo-json ``.json``                                              :func:`load_houseexpo_json`
houseexpo-png  ``.png`` in a folder named ``png_100px_per_m``         :func:`load_houseexpo_png`
ros-map        ``.yaml`` / ``.yml``, or a folder holding ``map.yaml`` :func:`load_ros_map`
grid-archive   ``.npz``                                               :func:`load_grid_archive`
raster         any other ``.png`` / ``.pgm`` / ``.npy``               :func:`load_raster` (needs ``source_resolution_m``)
============== ====================================================== ==========================

What :func:`save_map` round-trips (``load_map(saved, resolution_m=grid.resolution_m)``):

* ``.npz``: everything (cells, resolution, origin, name, source, coverage, start poses);
* ``.yaml`` / ``.yml`` (+ ``.pgm``): cells, resolution, origin and start poses; the coverage
  region is recomputed by the library's rule (identical for grids from these loaders);
* ``.npy`` / ``.png`` / ``.pgm``: cells only; pass ``source_resolution_m`` and ``origin_m``
  when loading.
"""

from __future__ import annotations

import os
from pathlib import Path

from senseexpo_gym.core.grid import OccupancyGrid
from senseexpo_gym.errors import ConfigError, MapFormatError, MapNotFoundError
from senseexpo_gym.loaders.collections import (
    COLLECTIONS,
    data_root,
    kth_xml_training_floors,
    list_collection,
    load_collection,
    load_collection_map,
)
from senseexpo_gym.loaders.houseexpo import HOUSEEXPO_PNG_FOLDER, load_houseexpo_json, load_houseexpo_png
from senseexpo_gym.loaders.raster import load_grid_archive, load_raster, save_grid_archive, save_raster
from senseexpo_gym.loaders.ros_map import load_ros_map, save_ros_map
from senseexpo_gym.loaders.splits import KTH_TEST_FLOORS, floor_id, is_test_floor, refuse_test_maps

__all__ = [
    "COLLECTIONS",
    "KTH_TEST_FLOORS",
    "MAP_FORMATS",
    "data_root",
    "detect_map_format",
    "floor_id",
    "is_test_floor",
    "kth_xml_training_floors",
    "list_collection",
    "load_collection",
    "load_collection_map",
    "load_map",
    "refuse_test_maps",
    "save_map",
]

KTH_GRID_FILE = "occ_map.npy"
ROS_MAP_FILE = "map.yaml"
MAP_FORMATS = ("kth-grid", "kth-xml", "houseexpo-json", "houseexpo-png", "ros-map", "grid-archive", "raster")
SUPPORTED_EXTENSIONS = ".xml, .json, .yaml, .yml, .npz, .png, .pgm, .npy (or a folder holding occ_map.npy or map.yaml)"
WRITABLE_EXTENSIONS = (".npz", ".yaml", ".yml", ".npy", ".png", ".pgm")


def detect_map_format(path: str | os.PathLike) -> str:
    """The format name (one of :data:`MAP_FORMATS`) that :func:`load_map` would use for ``path``."""
    path = Path(path)
    if not path.exists():
        raise MapNotFoundError(f"map not found: {path}")
    if path.is_dir():
        if (path / KTH_GRID_FILE).is_file():
            return "kth-grid"
        if (path / ROS_MAP_FILE).is_file():
            return "ros-map"
        raise MapFormatError(f"{path}: folder holds neither {KTH_GRID_FILE} nor {ROS_MAP_FILE}; supported: {SUPPORTED_EXTENSIONS}")
    extension = path.suffix.lower()
    if path.name == KTH_GRID_FILE:
        return "kth-grid"
    by_extension = {".xml": "kth-xml", ".json": "houseexpo-json", ".yaml": "ros-map", ".yml": "ros-map", ".npz": "grid-archive"}
    if extension in by_extension:
        return by_extension[extension]
    if extension == ".png" and path.parent.name == HOUSEEXPO_PNG_FOLDER:
        return "houseexpo-png"
    if extension in (".png", ".pgm", ".npy"):
        return "raster"
    raise MapFormatError(f"{path}: unsupported map extension {extension or '(none)'!r}; supported: {SUPPORTED_EXTENSIONS}")


def load_map(path: str | os.PathLike, resolution_m: float | None = 0.1, map_format: str | None = None, **options) -> OccupancyGrid:
    """Load any supported map at ``resolution_m`` (None: the file's own resolution); ``options`` go to the format's loader.

    Raises :class:`MapNotFoundError` for a missing path and a ``ValueError`` subclass of the
    library (:class:`MapFormatError`, :class:`MapContentError`, :class:`StartPoseError`) for bad content.
    """
    path = Path(path)
    if map_format is None:
        map_format = detect_map_format(path)
    elif map_format not in MAP_FORMATS:
        raise MapFormatError(f"{path}: unknown map_format {map_format!r}; known: {', '.join(MAP_FORMATS)}")
    elif not path.exists():
        raise MapNotFoundError(f"map not found: {path}")
    if map_format == "kth-grid":
        from senseexpo_gym.loaders.kth_grid import NATIVE_RESOLUTION_M, load_kth_grid

        return load_kth_grid(path, resolution_m=NATIVE_RESOLUTION_M if resolution_m is None else resolution_m, **options)
    if map_format == "kth-xml":
        from senseexpo_gym.loaders.kth_xml import load_kth_xml

        if resolution_m is None:
            raise ConfigError(f"{path}: a KTH XML plan has no resolution of its own; pass resolution_m= (metres per cell)")
        return load_kth_xml(path, resolution_m=resolution_m, **options)
    if map_format == "ros-map" and path.is_dir():
        path = path / ROS_MAP_FILE
    loader = {
        "houseexpo-json": load_houseexpo_json,
        "houseexpo-png": load_houseexpo_png,
        "ros-map": load_ros_map,
        "grid-archive": load_grid_archive,
        "raster": load_raster,
    }[map_format]
    return loader(path, resolution_m=resolution_m, **options)


def save_map(grid: OccupancyGrid, path: str | os.PathLike) -> Path:
    """Write ``grid`` in the format its extension names (.npz, .yaml/.yml + .pgm, .npy, .png, .pgm), atomically; see the module doc."""
    path = Path(path)
    extension = path.suffix.lower()
    if extension == ".npz":
        return save_grid_archive(grid, path)
    if extension in (".yaml", ".yml"):
        return save_ros_map(grid, path)
    if extension in (".npy", ".png", ".pgm"):
        return save_raster(grid, path)
    raise MapFormatError(f"{path}: cannot write extension {extension or '(none)'!r}; writable: {', '.join(WRITABLE_EXTENSIONS)}")
