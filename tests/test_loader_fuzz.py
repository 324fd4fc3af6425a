"""Bad input to the map loaders: each raises a library error naming the file and the problem; fuzzed real files never crash.

The fuzzers corrupt real files (truncation, bit flips aimed mostly at headers, overwritten
or random bytes) with hypothesis; set ``SENSEEXPO_FUZZ_EXAMPLES`` (default 200 per target)
higher for a longer session.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from senseexpo_gym.core.grid import OccupancyGrid
from senseexpo_gym.errors import MapContentError, MapFormatError, MapNotFoundError, SenseExpoError, StartPoseError
from senseexpo_gym.loaders import load_map, save_map

FUZZ_SETTINGS = settings(
    max_examples=int(os.environ.get("SENSEEXPO_FUZZ_EXAMPLES", "200")),
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
MRPB_YAML = "mrpb/5cm/narrow_graph/map.yaml"
HOUSEEXPO_PNG = "houseexpo/png_100px_per_m/06a0e96d04560015cb2062975f94cac4.png"
HOUSEEXPO_JSON = "houseexpo/json/1f99717550c31ae321ca2313edceedcc.json"
KTH_XML = "kth/xml/A0043021/50053293.xml"
MRPB_CONFIG = "mrpb/10cm/narrow_graph/config.txt"  # the start poses of the 5 cm narrow_graph map too


def ros_map_copy(data_root: Path, folder: Path, yaml_text: str | None = None) -> Path:
    """A copy of a real MRPB map in ``folder`` (optionally with another YAML text)."""
    folder.mkdir(parents=True, exist_ok=True)
    source = data_root / MRPB_YAML
    (folder / "map.pgm").write_bytes((source.parent / "map.pgm").read_bytes())
    (folder / "map.yaml").write_text(source.read_text() if yaml_text is None else yaml_text)
    return folder / "map.yaml"


@contextlib.contextmanager
def raises_naming(error_type, path: Path, *fragments: str):
    """pytest.raises for a library error whose message names the file and every fragment of the problem."""
    with pytest.raises(error_type) as info:
        yield info
    message = str(info.value)
    assert path.name in message, f"{message!r} does not name {path.name}"
    for fragment in fragments:
        assert fragment in message, f"{message!r} does not say {fragment!r}"


# ---------------------------------------------------------------------- files that are missing or of no known kind
def test_missing_file_and_unknown_extension(tmp_path):
    with raises_naming(MapNotFoundError, tmp_path / "nope.png", "not found"):
        load_map(tmp_path / "nope.png")
    (tmp_path / "plan.bmp").write_bytes(b"BM")
    with raises_naming(MapFormatError, tmp_path / "plan.bmp", "unsupported map extension", ".yaml", ".xml", ".npz"):
        load_map(tmp_path / "plan.bmp")
    (tmp_path / "empty_folder").mkdir()
    with raises_naming(MapFormatError, tmp_path / "empty_folder", "occ_map.npy"):
        load_map(tmp_path / "empty_folder")
    with raises_naming(MapFormatError, tmp_path / "plan.bmp", "unknown map_format"):
        load_map(tmp_path / "plan.bmp", map_format="bitmap")


# ---------------------------------------------------------------------- corrupt rasters
@pytest.mark.parametrize("name", ["corrupt.png", "corrupt.pgm", "png_100px_per_m/corrupt.png"])
def test_corrupt_and_empty_images(tmp_path, name):
    path = tmp_path / name
    path.parent.mkdir(exist_ok=True)
    path.write_bytes(b"\x89PNG\r\n\x1a\n this is not an image")
    with raises_naming(MapFormatError, path, "not a readable image"):
        load_map(path, source_resolution_m=0.05)
    path.write_bytes(b"")
    with raises_naming(MapFormatError, path, "empty"):
        load_map(path, source_resolution_m=0.05)


def test_truncated_real_png_and_pgm(data_root, tmp_path):
    png = (data_root / HOUSEEXPO_PNG).read_bytes()
    (tmp_path / "png_100px_per_m").mkdir()
    path = tmp_path / "png_100px_per_m" / "cut.png"
    path.write_bytes(png[: len(png) // 2])
    with raises_naming(MapFormatError, path, "not a readable image"):
        load_map(path)
    yaml_path = ros_map_copy(data_root, tmp_path / "ros")
    pgm = (tmp_path / "ros" / "map.pgm").read_bytes()
    (tmp_path / "ros" / "map.pgm").write_bytes(pgm[:20])
    with raises_naming(MapFormatError, tmp_path / "ros" / "map.pgm", "not a readable image"):
        load_map(yaml_path)


def test_16_bit_and_colour_images(tmp_path):
    cv2.imwrite(str(tmp_path / "deep.png"), np.full((8, 8), 60000, dtype=np.uint16))
    with raises_naming(MapFormatError, tmp_path / "deep.png", "uint16", "8-bit"):
        load_map(tmp_path / "deep.png", source_resolution_m=0.1)
    (tmp_path / "png_100px_per_m").mkdir()
    cv2.imwrite(str(tmp_path / "png_100px_per_m" / "colour.png"), np.full((60, 60, 3), 255, dtype=np.uint8))
    with raises_naming(MapFormatError, tmp_path / "png_100px_per_m" / "colour.png", "greyscale"):
        load_map(tmp_path / "png_100px_per_m" / "colour.png")


def test_plain_raster_without_resolution(tmp_path):
    cv2.imwrite(str(tmp_path / "plain.pgm"), np.full((8, 8), 254, dtype=np.uint8))
    with raises_naming(MapFormatError, tmp_path / "plain.pgm", "source_resolution_m"):
        load_map(tmp_path / "plain.pgm")


@pytest.mark.parametrize(
    "content, problem",
    [
        (b"\x93NUMPY garbage", "not a readable NPY"),
        (pickle.dumps([1, 2, 3]), "not a readable NPY"),
        (np.zeros((3, 3), dtype=object), "not a readable NPY"),  # needs pickles, which are refused
        (np.zeros((3, 3), dtype=bool), "unsupported NPY dtype bool"),
        (np.zeros((3, 3, 2), dtype=np.uint8), "2-D"),
        (np.full((3, 3), 7, dtype=np.uint8), "codes 0 free, 1 unknown, 2 occupied"),
        (np.full((3, 3), 1.5), "probabilities in [0, 1]"),
        (np.full((3, 3), 2, dtype=np.uint8), "no free cell"),
    ],
)
def test_bad_npy(tmp_path, content, problem):
    path = tmp_path / "grid.npy"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        np.save(path, content, allow_pickle=True)
    error = MapContentError if problem == "no free cell" else MapFormatError
    with raises_naming(error, path, problem):
        load_map(path, source_resolution_m=0.1)


def test_bad_grid_archives(tmp_path):
    grid = OccupancyGrid(np.zeros((4, 4), dtype=np.uint8), 0.1)
    path = save_map(grid, tmp_path / "g.npz")
    with np.load(path) as archive:
        fields = dict(archive)
    np.savez(tmp_path / "partial.npz", **{k: v for k, v in fields.items() if k != "origin_m"})
    with raises_naming(MapFormatError, tmp_path / "partial.npz", "lacks", "origin_m"):
        load_map(tmp_path / "partial.npz")
    np.savez(tmp_path / "nocover.npz", **dict(fields, coverage=np.zeros((4, 4), dtype=bool)))
    with raises_naming(MapContentError, tmp_path / "nocover.npz", "coverage region is empty"):
        load_map(tmp_path / "nocover.npz")
    np.savez(tmp_path / "badres.npz", **dict(fields, resolution_m=np.float64(-1.0)))
    with raises_naming(MapFormatError, tmp_path / "badres.npz", "resolution_m must be a positive float"):
        load_map(tmp_path / "badres.npz")
    np.save(tmp_path / "single.npy", np.zeros((2, 2)))
    (tmp_path / "single.npz").write_bytes((tmp_path / "single.npy").read_bytes())
    with raises_naming(MapFormatError, tmp_path / "single.npz", "not a grid archive"):
        load_map(tmp_path / "single.npz")


# ---------------------------------------------------------------------- ROS YAML
@pytest.mark.parametrize("key", ["image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"])
def test_yaml_missing_a_key(data_root, tmp_path, key):
    text = "\n".join(line for line in (data_root / MRPB_YAML).read_text().splitlines() if not line.startswith(key + ":"))
    path = ros_map_copy(data_root, tmp_path, text)
    with raises_naming(MapFormatError, path, "missing map_server field", key):
        load_map(path)


@pytest.mark.parametrize(
    "replace, replacement, problem",
    [
        ("resolution: 0.050000", "resolution: -0.05", "resolution must be a positive number"),
        ("resolution: 0.050000", "resolution: fast", "resolution must be a positive number"),
        ("origin: [-7.000000, -7.000000, 0.000000]", "origin: [-7.0, -7.0]", "origin must be [x, y, yaw]"),
        ("negate: 0", "negate: 2", "negate must be 0 or 1"),
        ("free_thresh: 0.196", "free_thresh: 0.9", "free_thresh 0.9 exceeds occupied_thresh"),
        ("occupied_thresh: 0.65", "occupied_thresh: 1.65", "occupied_thresh must be a number in [0, 1]"),
        ("image: map.pgm", "image: [map.pgm]", "image must be a file name"),
        ("image: map.pgm", "image: map : : [", "not valid UTF-8 YAML"),
    ],
)
def test_yaml_malformed_fields(data_root, tmp_path, replace, replacement, problem):
    text = (data_root / MRPB_YAML).read_text()
    assert replace in text
    path = ros_map_copy(data_root, tmp_path, text.replace(replace, replacement))
    with raises_naming(MapFormatError, path, problem):
        load_map(path)


def test_yaml_not_a_mapping_and_missing_image(data_root, tmp_path):
    path = ros_map_copy(data_root, tmp_path, "- just\n- a list\n")
    with raises_naming(MapFormatError, path, "mapping"):
        load_map(path)
    text = (data_root / MRPB_YAML).read_text().replace("image: map.pgm", "image: elsewhere/gone.pgm")
    path = ros_map_copy(data_root, tmp_path, text)
    with raises_naming(MapNotFoundError, path, "gone.pgm", "does not exist"):
        load_map(path)


def test_ros_map_with_no_free_cell_or_none_left_after_resampling(tmp_path):
    doc = {"image": "m.pgm", "resolution": 0.05, "origin": [0.0, 0.0, 0.0], "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
    (tmp_path / "m.yaml").write_text(json.dumps(doc))
    cv2.imwrite(str(tmp_path / "m.pgm"), np.zeros((10, 10), dtype=np.uint8))
    with raises_naming(MapContentError, tmp_path / "m.yaml", "no free cell"):
        load_map(tmp_path / "m.yaml")
    checker = np.where(np.indices((10, 10)).sum(axis=0) % 2 == 0, 254, 0).astype(np.uint8)  # free cells, but isolated
    cv2.imwrite(str(tmp_path / "m.pgm"), checker)
    assert load_map(tmp_path / "m.yaml", resolution_m=None).free_mask.sum() == 50
    with raises_naming(MapContentError, tmp_path / "m.yaml", "no free cell"):
        load_map(tmp_path / "m.yaml", resolution_m=0.1)  # every 0.1 m cell holds a wall pixel
    with raises_naming(MapContentError, tmp_path / "m.yaml", "would need", "cells"):
        load_map(tmp_path / "m.yaml", resolution_m=1e-5)
    with raises_naming(SenseExpoError, tmp_path / "m.yaml", "resolution_m must be a positive number"):
        load_map(tmp_path / "m.yaml", resolution_m=0.0)


@pytest.mark.parametrize("where, problem", [("wall", "inside a wall"), ("unknown", "inside unknown space"), ("far", "off the map")])
def test_start_pose_in_a_wall_or_off_the_map(data_root, tmp_path, where, problem):
    path = ros_map_copy(data_root, tmp_path)
    grid = load_map(path, resolution_m=None)
    if where == "far":
        x_m, y_m = 100.0, 0.0
    else:
        rows, cols = np.nonzero(grid.occupied_mask if where == "wall" else grid.unknown_mask)
        x_m, y_m = grid.cell_to_world(rows[0] + 0.5, cols[0] + 0.5)
    path.write_text(path.read_text() + f"start_poses: [[{x_m}, {y_m}, 0.0]]\n")
    with raises_naming(StartPoseError, path, problem):
        load_map(path, resolution_m=None)


@pytest.mark.parametrize(
    "config, problem",
    [
        ('<arg name="initial_pose_x" default="1.0"/>\n<arg name="initial_pose_y" default="2.0"/>\n', "incomplete start pose"),
        ('<arg name="initial_pose_x" default="one"/>', "is not a number"),
        ('<arg name="initial_pose_x" default="1"/><arg name="initial_pose_x" default="2"/>', "repeated"),
        ("# Test 1\n", "no <arg"),
    ],
)
def test_malformed_mrpb_config(data_root, tmp_path, config, problem):
    path = ros_map_copy(data_root, tmp_path)
    (tmp_path / "config.txt").write_text(config)
    with raises_naming(MapFormatError, tmp_path / "config.txt", problem):
        load_map(path)


# ---------------------------------------------------------------------- JSON and XML
@pytest.mark.parametrize(
    "text, error, problem",
    [
        ('{"verts": [[0, 0], [1, 0]', MapFormatError, "not valid UTF-8 JSON"),
        ('{"bbox": {}}', MapFormatError, "'verts'"),
        ('{"verts": [[0, 0], [1, 0]]}', MapFormatError, "at least 3"),
        ('{"verts": [[0, 0], [1, "a"], [1, 1]]}', MapFormatError, "number pairs"),
        ('{"verts": [[0, 0], [1, NaN], [1, 1]]}', MapFormatError, "non-finite"),
        ('{"verts": [[0, 0], [100000, 0], [0, 100000]]}', MapContentError, "too large"),
        ('{"verts": [[0, 0], [0.001, 0], [0, 0.001]]}', MapContentError, "no free cell"),
        ("[1, 2, 3]", MapFormatError, "'verts'"),
    ],
)
def test_malformed_houseexpo_json(tmp_path, text, error, problem):
    path = tmp_path / "house.json"
    path.write_text(text)
    with raises_naming(error, path, problem):
        load_map(path)


@pytest.mark.parametrize(
    "text",
    [
        "<floor><space>",  # not well-formed
        "not xml at all",
        '<?xml version="1.0"?><floor BuildingName="B" FloorName="F"></floor>',  # no Scale, no spaces
    ],
)
def test_malformed_kth_xml(tmp_path, text):
    path = tmp_path / "floor.xml"
    path.write_text(text)
    with raises_naming(MapFormatError, path):
        load_map(path)


# ---------------------------------------------------------------------- fuzzing real files
def mutations(size: int) -> st.SearchStrategy:
    """Small descriptions of a corruption of ``size`` real bytes (printed when a case fails, unlike the bytes)."""
    header = min(size, 160)  # flips are often aimed at the header, where parsers decide sizes
    position = st.one_of(st.integers(0, header - 1), st.integers(0, size - 1))
    return st.one_of(
        st.tuples(st.just("truncate"), st.integers(0, size - 1)),
        st.tuples(st.just("flip"), st.lists(st.tuples(position, st.integers(0, 7)), min_size=1, max_size=6)),
        st.tuples(st.just("splice"), st.integers(0, size - 1), st.binary(min_size=1, max_size=64)),
        st.tuples(st.just("random"), st.binary(max_size=600)),
    )


def corrupt(data: bytes, mutation: tuple) -> bytes:
    """Apply a mutation drawn from :func:`mutations`: truncation, bit flips, overwritten bytes, or random bytes."""
    kind = mutation[0]
    if kind == "truncate":
        return data[: mutation[1]]
    if kind == "random":
        return mutation[1]
    buffer = bytearray(data)
    if kind == "flip":
        for position, bit in mutation[1]:
            buffer[position] ^= 1 << bit
    else:
        start, patch = mutation[1], mutation[2]
        buffer[start : start + len(patch)] = patch
    return bytes(buffer)


def assert_loads_or_raises_library_error(path: Path, **options) -> None:
    """A load either succeeds or raises one of the library's errors, whose message names a file in the map's folder."""
    try:
        grid = load_map(path, **options)
    except SenseExpoError as error:
        assert str(path.parent) in str(error), str(error)
    else:
        assert isinstance(grid, OccupancyGrid) and grid.coverage.any()


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def real_bytes(data_root, fuzz_dir) -> dict[str, bytes]:
    """The real files the fuzzers corrupt (NPY and NPZ written from the 5 cm narrow_graph map)."""
    grid = load_map(data_root / MRPB_YAML, resolution_m=None)
    npy = io.BytesIO()
    np.save(npy, grid.cells)
    return {
        "png": (data_root / HOUSEEXPO_PNG).read_bytes(),
        "json": (data_root / HOUSEEXPO_JSON).read_bytes(),
        "xml": (data_root / KTH_XML).read_bytes(),
        "yaml": (data_root / MRPB_YAML).read_bytes(),
        "pgm": (data_root / MRPB_YAML).with_name("map.pgm").read_bytes(),
        "config": (data_root / MRPB_CONFIG).read_bytes(),
        "npy": npy.getvalue(),
        "npz": save_map(grid, fuzz_dir / "source.npz").read_bytes(),
    }


def _fuzz_target(fuzz_dir: Path, name: str) -> Path:
    path = fuzz_dir / name
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


@pytest.mark.parametrize(
    "kind, filename, options",
    [
        ("png", "png_100px_per_m/house.png", {}),
        ("png", "plain/house.png", {"source_resolution_m": 0.01}),
        ("json", "json/house.json", {}),
        ("xml", "xml/floor.xml", {}),
        ("npy", "npy/cells.npy", {"source_resolution_m": 0.05}),
        ("npz", "npz/grid.npz", {}),
    ],
)
def test_fuzzed_single_file_formats(real_bytes, fuzz_dir, kind, filename, options):
    path = _fuzz_target(fuzz_dir, filename)

    data = real_bytes[kind]

    @FUZZ_SETTINGS
    @given(mutation=mutations(len(data)))
    def run(mutation: tuple) -> None:
        path.write_bytes(corrupt(data, mutation))
        assert_loads_or_raises_library_error(path, **options)

    run()


@pytest.mark.parametrize("part", ["yaml", "pgm", "config"])
def test_fuzzed_ros_map_parts(data_root, real_bytes, fuzz_dir, part):
    folder = fuzz_dir / f"ros_{part}"
    yaml_path = ros_map_copy(data_root, folder)
    (folder / "config.txt").write_bytes(real_bytes["config"])
    target = {"yaml": yaml_path, "pgm": folder / "map.pgm", "config": folder / "config.txt"}[part]

    data = real_bytes[part]

    @FUZZ_SETTINGS
    @given(mutation=mutations(len(data)))
    def run(mutation: tuple) -> None:
        target.write_bytes(corrupt(data, mutation))
        assert_loads_or_raises_library_error(yaml_path, resolution_m=None)

    run()


