"""Plain rasters (8-bit PNG / PGM images, NPY arrays) and the library's NPZ grid archive: read and write.

Value conventions (validated; anything else raises :class:`MapFormatError` naming the file):

* **8-bit image** (PNG / PGM, grey or colour): read exactly as ROS ``map_server`` reads it
  (see :func:`codes_from_image`): the channel mean ``v`` (after ``negate``) gives the
  occupancy probability ``p = (255 - v) / 255``; ``p > occupied_thresh`` is OCCUPIED,
  ``p < free_thresh`` is FREE, anything between is UNKNOWN. The defaults are map_server's
  (0.65 / 0.196), so map_saver's values read back as 254 = free, 205 = unknown, 0 = occupied;
  those are also the values this module writes. 16-bit images are rejected.
* **NPY**: a 2-D array of either integer codes (any integer dtype, values in {0 free,
  1 unknown, 2 occupied}, the library's own codes) or floating occupancy probabilities in
  [0, 1] with NaN = unknown, thresholded like an image. Booleans and other dtypes are
  rejected because their meaning (free? occupied?) is ambiguous.
* **NPZ** (grid archive): every field of an :class:`OccupancyGrid` (cells, resolution,
  origin, name, source, coverage, start poses); the one format that round-trips a grid whole.

Neither an image nor an NPY carries a resolution or an origin: pass ``source_resolution_m``
(required) and ``origin_m`` (default (0, 0)).
"""

from __future__ import annotations

import io
import os
import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose
from senseexpo_gym.atomic import atomic_write_bytes
from senseexpo_gym.errors import MapFormatError, MapNotFoundError
from senseexpo_gym.loaders.starts import finish_loaded_grid

ROS_DEFAULT_OCCUPIED_THRESH = 0.65
ROS_DEFAULT_FREE_THRESH = 0.196
ROS_MODES = ("trinary", "scale", "raw")

# map_saver's pixel values, written for FREE / UNKNOWN / OCCUPIED (index = code).
PIXEL_OF_CODE = np.array([254, 205, 0], dtype=np.uint8)

IMAGE_EXTENSIONS = (".png", ".pgm")
RASTER_EXTENSIONS = IMAGE_EXTENSIONS + (".npy",)
# What np.load raises on corrupt bytes (header parsing uses ast / tokenize; zip members fail CRC or zlib checks).
_NUMPY_LOAD_ERRORS = (
    ValueError, OSError, EOFError, TypeError, KeyError, SyntaxError, tokenize.TokenError, OverflowError, MemoryError,
    zipfile.BadZipFile, zlib.error, RuntimeError,
)
ARCHIVE_KEYS = ("cells", "resolution_m", "origin_m", "name", "source", "coverage", "start_poses")


# ---------------------------------------------------------------------- file access
def read_file_bytes(path: Path) -> bytes:
    """The bytes of a map file; a missing file is a :class:`MapNotFoundError`, an empty one a :class:`MapFormatError`."""
    path = Path(path)
    if not path.exists():
        raise MapNotFoundError(f"map file not found: {path}")
    if not path.is_file():
        raise MapFormatError(f"{path}: expected a file, found a folder or special file")
    try:
        data = path.read_bytes()
    except OSError as error:
        raise MapFormatError(f"{path}: cannot be read ({error.strerror or error})") from None
    if not data:
        raise MapFormatError(f"{path}: the file is empty (0 bytes)")
    return data


def write_file_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so readers never see half a file (see :mod:`senseexpo_gym.atomic`)."""
    atomic_write_bytes(path, data)


# ---------------------------------------------------------------------- decoding
def decode_8bit_image(data: bytes, path: Path) -> np.ndarray:
    """Decode PNG / PGM bytes as they are stored (grey or colour, alpha kept); corrupt or non-8-bit data is a MapFormatError."""
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise MapFormatError(f"{path}: not a readable image (corrupt, truncated or not PNG/PGM)")
    if image.dtype != np.uint8:
        raise MapFormatError(f"{path}: {image.dtype} image; only 8-bit images are supported")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    return image


def check_thresholds(occupied_thresh: float, free_thresh: float, where: str) -> None:
    """Require ``0 <= free_thresh <= occupied_thresh <= 1`` (map_server's meaning of the two thresholds)."""
    for field, value in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0.0 <= float(value) <= 1.0):
            raise MapFormatError(f"{where}: {field} must be a number in [0, 1], got {value!r}")
    if free_thresh > occupied_thresh:
        raise MapFormatError(f"{where}: free_thresh {free_thresh} exceeds occupied_thresh {occupied_thresh}")


def codes_from_probability(p_occupied: np.ndarray, occupied_thresh: float, free_thresh: float) -> np.ndarray:
    """Cell codes from occupancy probabilities: ``p > occupied_thresh`` occupied, ``p < free_thresh`` free, else (and NaN) unknown."""
    cells = np.full(p_occupied.shape, UNKNOWN, dtype=np.uint8)
    with np.errstate(invalid="ignore"):
        cells[p_occupied < free_thresh] = FREE
        cells[p_occupied > occupied_thresh] = OCCUPIED
    return cells


def codes_from_image(
    image: np.ndarray,
    path: Path,
    negate: bool = False,
    occupied_thresh: float = ROS_DEFAULT_OCCUPIED_THRESH,
    free_thresh: float = ROS_DEFAULT_FREE_THRESH,
    mode: str = "trinary",
) -> np.ndarray:
    """Cell codes from an 8-bit image, as ROS map_server's image loader computes them.

    The channels are averaged (alpha included in trinary mode, excluded otherwise, as
    map_server does); ``negate`` flips the mean; ``p = (255 - v) / 255`` is thresholded.
    ``scale`` mode's intermediate probabilities have no code in a three-code grid and read
    as unknown (as in trinary); ``raw`` mode reads ``v`` as an occupancy percentage
    (``p = v / 100``, values above 100 unknown) before the same thresholds.
    """
    where = str(path)
    check_thresholds(occupied_thresh, free_thresh, where)
    if mode not in ROS_MODES:
        raise MapFormatError(f"{where}: mode {mode!r} is not one of {', '.join(ROS_MODES)}")
    if image.ndim == 3:
        has_alpha = image.shape[2] in (2, 4)
        channels = image if (mode == "trinary" or not has_alpha) else image[:, :, :-1]
        value = channels.mean(axis=2, dtype=np.float64)
    else:
        value = image.astype(np.float64)
    if negate:
        value = 255.0 - value
    if mode == "raw":
        p_occupied = np.where(value <= 100.0, value / 100.0, np.nan)
    else:
        p_occupied = (255.0 - value) / 255.0
    return codes_from_probability(p_occupied, occupied_thresh, free_thresh)


def codes_from_array(array: np.ndarray, path: Path, occupied_thresh: float, free_thresh: float) -> np.ndarray:
    """Cell codes from an NPY array: integer codes 0/1/2 kept, float probabilities in [0, 1] (NaN unknown) thresholded."""
    where = str(path)
    if array.ndim != 2 or array.shape[0] < 1 or array.shape[1] < 1:
        raise MapFormatError(f"{where}: expected a non-empty 2-D array, got shape {array.shape}")
    if array.dtype.kind in "iu":
        low, high = int(array.min()), int(array.max())
        if low < 0 or high > int(OCCUPIED):
            raise MapFormatError(
                f"{where}: integer NPY must hold the codes 0 free, 1 unknown, 2 occupied; found values {low}..{high}"
                " (save 8-bit image values as PNG/PGM instead)"
            )
        return array.astype(np.uint8)
    if array.dtype.kind == "f":
        finite = array[~np.isnan(array)]
        if finite.size and (finite.min() < 0.0 or finite.max() > 1.0):
            raise MapFormatError(
                f"{where}: float NPY must hold occupancy probabilities in [0, 1] (NaN = unknown); "
                f"found {float(finite.min())}..{float(finite.max())}"
            )
        check_thresholds(occupied_thresh, free_thresh, where)
        return codes_from_probability(array, occupied_thresh, free_thresh)
    raise MapFormatError(f"{where}: unsupported NPY dtype {array.dtype}; use integer codes 0/1/2 or float probabilities")


def _load_npy_array(data: bytes, path: Path) -> np.ndarray:
    """np.load of NPY bytes without pickles, every failure turned into a MapFormatError."""
    try:
        array = np.load(io.BytesIO(data), allow_pickle=False)
    except _NUMPY_LOAD_ERRORS as error:
        raise MapFormatError(f"{path}: not a readable NPY array ({type(error).__name__}: {error})") from None
    if not isinstance(array, np.ndarray):
        raise MapFormatError(f"{path}: holds an NPZ archive, not a single NPY array")
    return array


# ---------------------------------------------------------------------- plain rasters
def load_raster(
    path: str | os.PathLike,
    source_resolution_m: float | None = None,
    resolution_m: float | None = 0.1,
    origin_m: Sequence[float] = (0.0, 0.0),
    negate: bool = False,
    occupied_thresh: float = ROS_DEFAULT_OCCUPIED_THRESH,
    free_thresh: float = ROS_DEFAULT_FREE_THRESH,
) -> OccupancyGrid:
    """A plain PNG / PGM / NPY map whose cells are ``source_resolution_m`` wide, at ``resolution_m`` (None: as stored).

    Coverage is the largest free region inside the walls' bounding box (no start poses);
    see :func:`senseexpo_gym.loaders.starts.coverage_region`.
    """
    path = Path(path)
    extension = path.suffix.lower()
    if extension not in RASTER_EXTENSIONS:
        raise MapFormatError(f"{path}: plain raster extension must be one of {', '.join(RASTER_EXTENSIONS)}")
    data = read_file_bytes(path)
    if source_resolution_m is None:
        raise MapFormatError(f"{path}: a plain {extension} carries no resolution; pass source_resolution_m= (metres per cell)")
    if extension == ".npy":
        cells = codes_from_array(_load_npy_array(data, path), path, occupied_thresh, free_thresh)
    else:
        cells = codes_from_image(decode_8bit_image(data, path), path, negate, occupied_thresh, free_thresh)
    return finish_loaded_grid(
        path,
        cells,
        native_resolution_m=source_resolution_m,
        resolution_m=resolution_m,
        origin_m=_origin_pair(origin_m, path),
        name=path.stem,
        source="raster",
    )


def image_from_codes(cells: np.ndarray) -> np.ndarray:
    """The 8-bit image map_saver would write for cell codes: 254 free, 205 unknown, 0 occupied."""
    return PIXEL_OF_CODE[np.asarray(cells, dtype=np.uint8)]


def encode_image(cells: np.ndarray, extension: str, path: Path) -> bytes:
    """PNG or PGM (binary P5) bytes of the map_saver image of the cells."""
    ok, encoded = cv2.imencode(extension, image_from_codes(cells))
    if not ok:
        raise MapFormatError(f"{path}: OpenCV could not encode the map as {extension}")
    return encoded.tobytes()


def save_raster(grid: OccupancyGrid, path: str | os.PathLike) -> Path:
    """Write the cells alone as PNG / PGM (map_saver values) or NPY (codes); resolution and origin are not stored."""
    path = Path(path)
    extension = path.suffix.lower()
    if extension == ".npy":
        buffer = io.BytesIO()
        np.save(buffer, np.asarray(grid.cells, dtype=np.uint8), allow_pickle=False)
        write_file_atomically(path, buffer.getvalue())
    elif extension in IMAGE_EXTENSIONS:
        write_file_atomically(path, encode_image(grid.cells, extension, path))
    else:
        raise MapFormatError(f"{path}: plain raster extension must be one of {', '.join(RASTER_EXTENSIONS)}")
    return path


# ---------------------------------------------------------------------- NPZ grid archive
def save_grid_archive(grid: OccupancyGrid, path: str | os.PathLike) -> Path:
    """Write every field of the grid to an ``.npz`` (no pickles) that :func:`load_grid_archive` reads back identically."""
    path = Path(path)
    buffer = io.BytesIO()
    np.savez_compressed(
        buffer,
        cells=np.asarray(grid.cells, dtype=np.uint8),
        resolution_m=np.float64(grid.resolution_m),
        origin_m=np.asarray(grid.origin_m, dtype=np.float64),
        name=np.str_(grid.name),
        source=np.str_(grid.source),
        coverage=np.asarray(grid.coverage, dtype=bool),
        start_poses=np.asarray([tuple(p) for p in grid.start_poses], dtype=np.float64).reshape(-1, 3),
    )
    write_file_atomically(path, buffer.getvalue())
    return path


def load_grid_archive(path: str | os.PathLike, resolution_m: float | None = 0.1) -> OccupancyGrid:
    """A grid saved by :func:`save_grid_archive`, resampled to ``resolution_m`` unless it is already there (or None)."""
    path = Path(path)
    data = read_file_bytes(path)
    try:
        archive = np.load(io.BytesIO(data), allow_pickle=False)
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise MapFormatError(f"{path}: holds a single NPY array, not a grid archive")
        with archive:
            missing = [key for key in ARCHIVE_KEYS if key not in archive.files]
            if missing:
                raise MapFormatError(f"{path}: grid archive lacks the field(s) {', '.join(missing)}")
            fields = {key: archive[key] for key in ARCHIVE_KEYS}
    except MapFormatError:
        raise
    except _NUMPY_LOAD_ERRORS as error:
        raise MapFormatError(f"{path}: not a readable grid archive ({type(error).__name__}: {error})") from None
    cells, coverage, poses = fields["cells"], fields["coverage"], fields["start_poses"]
    if cells.dtype != np.uint8 or cells.ndim != 2:
        raise MapFormatError(f"{path}: archive cells must be a 2-D uint8 array, got {cells.dtype} {cells.shape}")
    if coverage.dtype != bool or coverage.shape != cells.shape:
        raise MapFormatError(f"{path}: archive coverage must be a bool array of shape {cells.shape}, got {coverage.dtype} {coverage.shape}")
    if poses.dtype.kind != "f" or poses.ndim != 2 or poses.shape[1] != 3 or not np.all(np.isfinite(poses)):
        raise MapFormatError(f"{path}: archive start_poses must be a finite (N, 3) float array, got {poses.dtype} {poses.shape}")
    for key in ("name", "source"):
        if fields[key].dtype.kind != "U" or fields[key].ndim != 0:
            raise MapFormatError(f"{path}: archive {key} must be a string")
    resolution, origin = fields["resolution_m"], fields["origin_m"]
    if resolution.dtype.kind != "f" or resolution.ndim != 0 or not (np.isfinite(resolution) and resolution > 0):
        raise MapFormatError(f"{path}: archive resolution_m must be a positive float, got {resolution!r}")
    return finish_loaded_grid(
        path,
        cells,
        native_resolution_m=float(resolution),
        resolution_m=resolution_m,
        origin_m=_origin_pair(origin, path),
        name=str(fields["name"]),
        source=str(fields["source"]),
        start_poses=[Pose(*row) for row in poses.tolist()],
        coverage=coverage,
    )


def _origin_pair(origin_m: Sequence[float] | np.ndarray, path: Path) -> tuple[float, float]:
    """Validate an (x, y) origin in metres: two finite numbers."""
    try:
        values = np.asarray(origin_m, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        values = np.empty(0)
    if values.shape != (2,) or not np.all(np.isfinite(values)):
        raise MapFormatError(f"{path}: origin_m must be two finite numbers (x, y) in metres, got {origin_m!r}")
    return float(values[0]), float(values[1])
