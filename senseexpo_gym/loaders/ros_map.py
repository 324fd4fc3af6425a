"""ROS map_server maps (YAML + image, e.g. the MRPB benchmark) and MRPB ``config.txt`` start poses: read and write.

The YAML fields are read as ROS 1 map_server reads them: ``image`` (relative to the YAML's
folder unless absolute), ``resolution``, ``origin`` [x, y, yaw], ``negate``,
``occupied_thresh`` and ``free_thresh`` are required; ``mode`` (trinary, scale, raw) is
optional and defaults to trinary. Pixel values become cells as in
:func:`senseexpo_gym.loaders.raster.codes_from_image`. The image keeps its row order:
row 0 is the top of the map and ``origin`` is the world position of its lower-left
corner, which is exactly map_server's convention. A non-zero origin yaw (a rotated map)
is refused unless ``ignore_origin_yaw=True``, which drops it as many ROS nodes do.

MRPB's free outside: most MRPB worlds have doors to a free exterior that runs to the image
border. The cells are kept as the file has them (``exterior="keep"``) and the coverage
region stays inside the walls' bounding box (see :mod:`senseexpo_gym.loaders.starts`);
``exterior="unknown"`` makes the free cells outside that box non-traversable instead.

Start poses come, in this order of precedence, from ``start_poses_file`` (an MRPB
``config.txt``), the YAML's ``start_poses`` list (written by :func:`save_ros_map`; ignored
by map_server), or a ``config.txt`` beside the YAML.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import yaml

from senseexpo_gym.core.grid import FREE, UNKNOWN, OccupancyGrid, Pose
from senseexpo_gym.errors import ConfigError, MapFormatError, MapNotFoundError
from senseexpo_gym.loaders.raster import (
    ROS_MODES,
    check_thresholds,
    codes_from_image,
    decode_8bit_image,
    encode_image,
    read_file_bytes,
    write_file_atomically,
)
from senseexpo_gym.loaders.starts import finish_loaded_grid, walls_bounding_box

REQUIRED_YAML_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
MRPB_CONFIG_NAME = "config.txt"
EXTERIOR_CHOICES = ("keep", "unknown")
_MRPB_ARG = re.compile(r'<arg\s+name\s*=\s*"initial_pose_([xya])"\s+default\s*=\s*"([^"]*)"\s*/?>')


@dataclass(frozen=True)
class RosMapMetadata:
    """The fields of a map_server YAML, validated, with the image path resolved."""

    image_path: Path
    resolution_m: float
    origin_m: tuple[float, float]
    origin_yaw_rad: float
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str
    start_poses: tuple[Pose, ...]


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def read_ros_map_yaml(yaml_path: str | os.PathLike) -> RosMapMetadata:
    """Parse and validate a map_server YAML; every missing or malformed field is a MapFormatError naming file and field."""
    yaml_path = Path(yaml_path)
    data = read_file_bytes(yaml_path)
    try:
        doc = yaml.safe_load(data.decode("utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError, ValueError, OverflowError) as error:
        first_line = (str(error).splitlines() or [""])[0]
        raise MapFormatError(f"{yaml_path}: not valid UTF-8 YAML ({type(error).__name__}: {first_line})") from None
    if not isinstance(doc, dict):
        raise MapFormatError(f"{yaml_path}: a map_server YAML must be a mapping of fields, got {type(doc).__name__}")
    missing = [key for key in REQUIRED_YAML_KEYS if key not in doc]
    if missing:
        raise MapFormatError(f"{yaml_path}: missing map_server field(s) {', '.join(missing)}")
    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapFormatError(f"{yaml_path}: field image must be a file name, got {image!r}")
    resolution = doc["resolution"]
    if not _is_number(resolution) or resolution <= 0:
        raise MapFormatError(f"{yaml_path}: field resolution must be a positive number of metres per cell, got {resolution!r}")
    origin = doc["origin"]
    if not isinstance(origin, list) or len(origin) != 3 or not all(_is_number(v) for v in origin):
        raise MapFormatError(f"{yaml_path}: field origin must be [x, y, yaw] (three finite numbers), got {origin!r}")
    negate = doc["negate"]
    if not isinstance(negate, (int, bool)) or negate not in (0, 1):
        raise MapFormatError(f"{yaml_path}: field negate must be 0 or 1, got {negate!r}")
    occupied_thresh, free_thresh = doc["occupied_thresh"], doc["free_thresh"]
    check_thresholds(occupied_thresh, free_thresh, str(yaml_path))
    mode = doc.get("mode", "trinary")
    if mode not in ROS_MODES:
        raise MapFormatError(f"{yaml_path}: field mode must be one of {', '.join(ROS_MODES)}, got {mode!r}")
    image_path = Path(image.strip())
    if not image_path.is_absolute():
        image_path = yaml_path.parent / image_path
    return RosMapMetadata(
        image_path=image_path,
        resolution_m=float(resolution),
        origin_m=(float(origin[0]), float(origin[1])),
        origin_yaw_rad=float(origin[2]),
        negate=bool(negate),
        occupied_thresh=float(occupied_thresh),
        free_thresh=float(free_thresh),
        mode=mode,
        start_poses=_yaml_start_poses(doc.get("start_poses", []), yaml_path),
    )


def _yaml_start_poses(value: object, yaml_path: Path) -> tuple[Pose, ...]:
    """The optional ``start_poses: [[x, y, yaw], ...]`` list of a YAML written by :func:`save_ros_map`."""
    if not isinstance(value, list) or not all(
        isinstance(p, list) and len(p) == 3 and all(_is_number(v) for v in p) for p in value
    ):
        raise MapFormatError(f"{yaml_path}: field start_poses must be a list of [x, y, yaw] number triples, got {value!r}")
    return tuple(Pose(*map(float, p)) for p in value)


def read_mrpb_start_poses(config_path: str | os.PathLike) -> tuple[Pose, ...]:
    """The ``initial_pose_x / _y / _a`` triples of an MRPB ``config.txt`` (map-frame metres and radians), in file order."""
    config_path = Path(config_path)
    text = read_file_bytes(config_path).decode("utf-8", errors="replace")
    poses: list[Pose] = []
    pending: dict[str, float] = {}
    for match in _MRPB_ARG.finditer(text):
        axis, raw = match.group(1), match.group(2)
        line = text.count("\n", 0, match.start()) + 1
        try:
            value = float(raw)
        except ValueError:
            raise MapFormatError(f"{config_path}:{line}: initial_pose_{axis} default {raw!r} is not a number") from None
        if not math.isfinite(value):
            raise MapFormatError(f"{config_path}:{line}: initial_pose_{axis} default {raw!r} is not finite")
        if axis in pending:
            raise MapFormatError(f"{config_path}:{line}: initial_pose_{axis} repeated before the pose was complete")
        pending[axis] = value
        if len(pending) == 3:
            poses.append(Pose(pending["x"], pending["y"], pending["a"]))
            pending = {}
    if pending:
        raise MapFormatError(f"{config_path}: incomplete start pose at the end (have {', '.join(sorted(pending))} of x, y, a)")
    if not poses:
        raise MapFormatError(f"{config_path}: no <arg name=\"initial_pose_x\" default=...> start poses found")
    return tuple(poses)


def ros_map_name(yaml_path: Path) -> str:
    """The map's name: the YAML's stem, or its folder's name for the ``<name>/map.yaml`` layout of MRPB."""
    return yaml_path.parent.name if yaml_path.stem == "map" and yaml_path.parent.name else yaml_path.stem


def load_ros_map(
    yaml_path: str | os.PathLike,
    resolution_m: float | None = 0.1,
    start_poses_file: str | os.PathLike | None = None,
    ignore_origin_yaw: bool = False,
    exterior: str = "keep",
) -> OccupancyGrid:
    """A ROS map_server map at ``resolution_m`` (None: the YAML's), with its start poses and coverage region.

    ``exterior="unknown"`` turns the free cells outside the walls' bounding box into UNKNOWN
    (non-traversable), for maps whose free outside runs to the image border (MRPB);
    the default ``"keep"`` keeps the cells as the file has them.
    """
    yaml_path = Path(yaml_path)
    if exterior not in EXTERIOR_CHOICES:
        raise ConfigError(f"{yaml_path}: exterior must be one of {', '.join(EXTERIOR_CHOICES)}, got {exterior!r}")
    meta = read_ros_map_yaml(yaml_path)
    if abs(meta.origin_yaw_rad) > 1e-9 and not ignore_origin_yaw:
        raise MapFormatError(
            f"{yaml_path}: origin yaw {meta.origin_yaw_rad} rad: rotated maps are not supported "
            "(pass ignore_origin_yaw=True to drop the rotation, as many ROS nodes do)"
        )
    if not meta.image_path.exists():
        raise MapNotFoundError(f"{yaml_path}: its image {meta.image_path} does not exist")
    image = decode_8bit_image(read_file_bytes(meta.image_path), meta.image_path)
    cells = codes_from_image(image, meta.image_path, meta.negate, meta.occupied_thresh, meta.free_thresh, meta.mode)
    if exterior == "unknown":
        cells[(cells == FREE) & ~walls_bounding_box(cells)] = UNKNOWN
    if start_poses_file is not None:
        poses = read_mrpb_start_poses(start_poses_file)
    elif meta.start_poses:
        poses = meta.start_poses
    elif (yaml_path.parent / MRPB_CONFIG_NAME).is_file():
        poses = read_mrpb_start_poses(yaml_path.parent / MRPB_CONFIG_NAME)
    else:
        poses = ()
    return finish_loaded_grid(
        yaml_path,
        cells,
        native_resolution_m=meta.resolution_m,
        resolution_m=resolution_m,
        origin_m=meta.origin_m,
        name=ros_map_name(yaml_path),
        source="ros-map",
        start_poses=poses,
    )


def save_ros_map(grid: OccupancyGrid, yaml_path: str | os.PathLike) -> Path:
    """Write ``<stem>.pgm`` (254 free / 205 unknown / 0 occupied) and the map_server YAML beside it, each atomically.

    Round trip through :func:`load_ros_map` at the grid's resolution: cells, resolution,
    origin and start poses are identical; the coverage region is recomputed by the library's
    rule (identical for grids that came from this package's loaders, but not for an
    arbitrary mask: use the NPZ archive for that).
    """
    yaml_path = Path(yaml_path)
    if yaml_path.suffix.lower() not in (".yaml", ".yml"):
        raise MapFormatError(f"{yaml_path}: a ROS map is written to a .yaml / .yml file")
    image_path = yaml_path.with_suffix(".pgm")
    fields = {
        "image": image_path.name,
        "resolution": float(grid.resolution_m),
        "origin": [float(grid.origin_m[0]), float(grid.origin_m[1]), 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        "mode": "trinary",
    }
    if grid.start_poses:
        fields["start_poses"] = [[float(v) for v in pose] for pose in grid.start_poses]
    write_file_atomically(image_path, encode_image(grid.cells, ".pgm", image_path))
    write_file_atomically(yaml_path, yaml.safe_dump(fields, sort_keys=False, default_flow_style=None).encode("utf-8"))
    return yaml_path
