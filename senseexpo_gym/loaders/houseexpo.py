"""HouseExpo floor plans, from the original JSON outlines or the 100 px/m PNG renderings.

Both formats describe a house by the region *inside* its outline (interior walls are
narrow notches of that outline, about 0.1 m wide). Both are turned into cells by the
same rule (:func:`cells_from_inside_mask`) on a raster of at most 0.01 m (HouseExpo's own
100 px/m; a JSON is drawn at the target resolution divided into whole sub-cells), then
resampled with occupancy winning:

* inside the outline: FREE;
* outside it, within ``wall_thickness_m`` of the inside: OCCUPIED (the walls; a notch
  becomes a wall as thick as the notch is wide);
* everything further out: UNKNOWN (the lidar and the robot treat it as blocking too).

The default ``wall_thickness_m = 0.1`` matches the width of HouseExpo's interior-wall
notches, so outer and inner walls come out equally thick. The coverage region is the
largest 4-connected free region at the returned resolution (HouseExpo publishes no start
poses); see :func:`senseexpo_gym.loaders.starts.coverage_region`.

World frames: a JSON grid keeps the JSON's metres (y up), with a border of
max(0.25 m, wall thickness + 2 cells) around the outline. A PNG (drawn by HouseExpo's renderer with OpenCV, row = JSON y, so upside
down) is flipped to y-up; its absolute offset is lost, so its origin is (0, 0) at the
lower-left corner of the image (25 px border included).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import cv2
import numpy as np

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from senseexpo_gym.errors import MapContentError, MapFormatError
from senseexpo_gym.loaders._raster import fill_polygon
from senseexpo_gym.loaders.raster import decode_8bit_image, read_file_bytes
from senseexpo_gym.loaders.starts import MAX_GRID_CELLS, finish_loaded_grid, positive_metres

HOUSEEXPO_PNG_RESOLUTION_M = 0.01  # 100 px per metre
HOUSEEXPO_BORDER_M = 0.25  # the renderer's 25 px border
DEFAULT_WALL_THICKNESS_M = 0.1
HOUSEEXPO_PNG_FOLDER = "png_100px_per_m"


def cells_from_inside_mask(inside: np.ndarray, wall_thickness_cells: float) -> np.ndarray:
    """Cell codes from a bool "inside the house" mask: inside free, a wall band of the given width outside it, the rest unknown.

    The band (distances from OpenCV's 5x5 mask, within 2 % of Euclidean) is at least 1.5
    cells wide, so every 8-neighbour of a free cell is free or wall.
    """
    inside = np.asarray(inside, dtype=bool)
    outside = np.logical_not(inside).astype(np.uint8)
    distance_cells = cv2.distanceTransform(outside, cv2.DIST_L2, cv2.DIST_MASK_5)
    cells = np.full(inside.shape, UNKNOWN, dtype=np.uint8)
    cells[(outside == 1) & (distance_cells <= max(float(wall_thickness_cells), 1.5) + 1e-6)] = OCCUPIED
    cells[inside] = FREE
    return cells


def read_houseexpo_outline(path: str | os.PathLike) -> np.ndarray:
    """The ``verts`` outline of a HouseExpo JSON as an (N, 2) float array of metres, validated."""
    path = Path(path)
    data = read_file_bytes(path)
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise MapFormatError(f"{path}: not valid UTF-8 JSON ({type(error).__name__}: {error})") from None
    if not isinstance(doc, dict) or "verts" not in doc:
        raise MapFormatError(f"{path}: a HouseExpo JSON must be an object with a 'verts' outline")
    try:
        verts = np.asarray(doc["verts"], dtype=np.float64)
    except (TypeError, ValueError):
        raise MapFormatError(f"{path}: 'verts' must be a list of [x, y] number pairs") from None
    if verts.ndim != 2 or verts.shape[1] != 2 or verts.shape[0] < 3:
        raise MapFormatError(f"{path}: 'verts' must hold at least 3 [x, y] pairs, got shape {verts.shape}")
    if not np.all(np.isfinite(verts)):
        raise MapFormatError(f"{path}: 'verts' holds a non-finite coordinate")
    return verts


def load_houseexpo_json(
    path: str | os.PathLike,
    resolution_m: float | None = 0.1,
    wall_thickness_m: float = DEFAULT_WALL_THICKNESS_M,
) -> OccupancyGrid:
    """A HouseExpo JSON outline rasterised at ``resolution_m`` (None: 0.01 m), walls ``wall_thickness_m`` thick."""
    path = Path(path)
    wall_m = positive_metres(wall_thickness_m, "wall_thickness_m", str(path))
    verts = read_houseexpo_outline(path)
    target_m = HOUSEEXPO_PNG_RESOLUTION_M if resolution_m is None else positive_metres(resolution_m, "resolution_m", str(path))
    # Draw on a raster of at most 0.01 m that divides the target cells exactly.
    subdivisions = max(1, round(target_m / HOUSEEXPO_PNG_RESOLUTION_M))
    draw_m = target_m / subdivisions
    border_m = max(HOUSEEXPO_BORDER_M, wall_m + 2 * target_m)
    low, high = verts.min(axis=0) - border_m, verts.max(axis=0) + border_m
    width, height = (int(math.ceil((high[i] - low[i]) / target_m - 1e-9)) * subdivisions for i in (0, 1))
    if width * height > MAX_GRID_CELLS:
        raise MapContentError(f"{path}: the outline spans {high - low} m, too large to draw at {draw_m} m ({width} x {height} cells)")
    cols = (verts[:, 0] - low[0]) / draw_m
    rows = height - (verts[:, 1] - low[1]) / draw_m
    canvas = np.zeros((height, width), dtype=np.uint8)
    fill_polygon(canvas, np.stack([cols, rows], axis=1), 1)
    cells = cells_from_inside_mask(canvas.astype(bool), wall_m / draw_m)
    return finish_loaded_grid(
        path,
        cells,
        native_resolution_m=draw_m,
        resolution_m=target_m,
        origin_m=(float(low[0]), float(low[1])),
        name=path.stem,
        source="houseexpo-json",
    )


def load_houseexpo_png(
    path: str | os.PathLike,
    resolution_m: float | None = 0.1,
    wall_thickness_m: float = DEFAULT_WALL_THICKNESS_M,
    source_resolution_m: float = HOUSEEXPO_PNG_RESOLUTION_M,
) -> OccupancyGrid:
    """A HouseExpo PNG (>= 128 inside, < 128 wall or outside) at ``resolution_m`` (None: as stored, 0.01 m)."""
    path = Path(path)
    image = decode_8bit_image(read_file_bytes(path), path)
    if image.ndim != 2:
        raise MapFormatError(f"{path}: a HouseExpo PNG is 8-bit greyscale, got {image.shape[2]} channels")
    inside = np.flipud(image >= 128)
    wall_m = positive_metres(wall_thickness_m, "wall_thickness_m", str(path))
    wall_cells = wall_m / positive_metres(source_resolution_m, "source_resolution_m", str(path))
    return finish_loaded_grid(
        path,
        cells_from_inside_mask(inside, wall_cells),
        native_resolution_m=source_resolution_m,
        resolution_m=resolution_m,
        origin_m=(0.0, 0.0),
        name=path.stem,
        source="houseexpo-png",
    )
