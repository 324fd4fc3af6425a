"""The map loaders on the real maps (HouseExpo JSON / PNG, MRPB ROS maps, KTH via the dispatcher), writers and collections."""

from __future__ import annotations

import functools
import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose, components_containing
from senseexpo_gym.errors import ConfigError, MapFormatError, MapNotFoundError, StartPoseError
from senseexpo_gym.loaders import (
    COLLECTIONS,
    detect_map_format,
    kth_xml_training_floors,
    list_collection,
    load_collection,
    load_collection_map,
    load_map,
    save_map,
)
from senseexpo_gym.loaders import collections as map_collections
from senseexpo_gym.loaders import data_root as data_root_of_package
from senseexpo_gym.loaders.houseexpo import cells_from_inside_mask
from senseexpo_gym.loaders.ros_map import read_mrpb_start_poses
from senseexpo_gym.loaders.starts import random_free_pose, start_poses, walls_bounding_box

MY_COLLECTIONS = ("houseexpo", "houseexpo-json", "mrpb", "mrpb-5cm")
MRPB_OPEN_WORLDS = {"maze", "narrow_graph", "office01add", "room02"}  # free outside reaches the image border
MRPB_START_COUNTS = {"maze": 3, "narrow_graph": 3, "office01add": 3, "room02": 3, "track": 1}


def load_real(path: Path, resolution_m: float | None = 0.1, **options) -> OccupancyGrid:
    """Load a real map with its collection's options (``<root>/mrpb/<res>/<name>/map.yaml`` or ``<root>/houseexpo/<kind>/<file>``)."""
    if "mrpb" in path.parts:
        name, root = ("mrpb-5cm" if "5cm" in path.parts else "mrpb"), path.parents[3]
    else:
        name, root = ("houseexpo" if path.suffix == ".png" else "houseexpo-json"), path.parents[2]
    return load_collection_map(name, path, root, resolution_m, **options)


@functools.lru_cache(maxsize=None)
def load_cached(path: Path, resolution_m: float | None = 0.1) -> OccupancyGrid:
    return load_real(path, resolution_m)


# ---------------------------------------------------------------------- collections and data root
def test_collections_list_the_expected_files(data_root):
    expected = {"kth": 11, "kth-xml": 160, "houseexpo": 70, "houseexpo-json": 4, "mrpb": 5, "mrpb-5cm": 6}
    assert set(COLLECTIONS) == set(expected)
    for name, count in expected.items():
        paths = list_collection(name, data_root)
        assert len(paths) == count, name
        assert paths == sorted(paths)
    assert all(p.is_dir() and (p / "occ_map.npy").is_file() for p in list_collection("kth", data_root))
    xml = list_collection("kth-xml", data_root)
    assert len({p.read_bytes() for p in xml}) == len(xml) == len(list((data_root / "kth/xml").glob("**/*.xml"))) - 9


def test_kth_xml_training_floors_leave_out_every_test_floor(data_root):
    test_names = {p.name for p in list_collection("kth", data_root)}
    training = kth_xml_training_floors(data_root)
    assert not {p.stem for p in training} & test_names
    held_out = [p for p in list_collection("kth-xml", data_root) if p not in training]
    assert sorted(p.stem for p in held_out) == sorted(test_names)  # each test floor has exactly one (deduplicated) XML
    assert len(training) == 149


def test_data_root_argument_env_var_and_missing(data_root, monkeypatch, tmp_path):
    assert data_root_of_package is map_collections.data_root
    assert map_collections.data_root(data_root) == data_root
    monkeypatch.setenv("SENSEEXPO_DATA", str(data_root))
    assert map_collections.data_root() == data_root
    monkeypatch.setenv("SENSEEXPO_DATA", str(tmp_path / "nowhere"))
    with pytest.raises(MapNotFoundError, match="SENSEEXPO_DATA"):
        map_collections.data_root()
    monkeypatch.delenv("SENSEEXPO_DATA")
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    monkeypatch.setattr(map_collections, "_REPO_ROOT", tmp_path / "repo")
    with pytest.raises(MapNotFoundError, match="set SENSEEXPO_DATA"):
        map_collections.data_root()
    (tmp_path / "shared" / "maps").mkdir(parents=True)  # ../shared/maps from the current directory
    assert map_collections.data_root() == (tmp_path / "shared" / "maps").resolve()
    with pytest.raises(MapNotFoundError, match="not a folder"):
        map_collections.data_root(tmp_path / "missing")
    with pytest.raises(ConfigError, match="unknown map collection"):
        list_collection("kth-png", data_root)


def test_detect_map_format_on_real_paths(data_root):
    assert detect_map_format(data_root / "kth/grids/50015847") == "kth-grid"
    assert detect_map_format(data_root / "kth/grids/50015847/occ_map.npy") == "kth-grid"
    assert detect_map_format(list_collection("kth-xml", data_root)[0]) == "kth-xml"
    assert detect_map_format(list_collection("houseexpo", data_root)[0]) == "houseexpo-png"
    assert detect_map_format(list_collection("houseexpo-json", data_root)[0]) == "houseexpo-json"
    assert detect_map_format(data_root / "mrpb/10cm/room02/map.yaml") == "ros-map"
    assert detect_map_format(data_root / "mrpb/10cm/room02") == "ros-map"
    with pytest.raises(MapFormatError, match=r"unsupported map extension '\.txt'.*\.yaml"):
        detect_map_format(data_root / "mrpb/10cm/room02/config.txt")


# ---------------------------------------------------------------------- every real map
@pytest.mark.parametrize("collection", MY_COLLECTIONS)
def test_every_real_map_loads_with_plausible_size_and_coverage(data_root, collection):
    for path in list_collection(collection, data_root):
        grid = load_cached(path)
        width_m, height_m = grid.size_m
        assert grid.resolution_m == 0.1
        assert grid.cells.dtype == np.uint8 and grid.coverage.any()
        if collection.startswith("houseexpo"):
            assert 3.0 <= min(width_m, height_m) and max(width_m, height_m) <= 40.0, path
            assert 5.0 <= grid.coverage_area_m2 <= (width_m - 0.5) * (height_m - 0.5), path  # inside the 0.25 m border
        if collection == "houseexpo":
            image_rows, image_cols = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE).shape
            assert grid.shape == (math.ceil(image_rows / 10), math.ceil(image_cols / 10))
        if collection.startswith("mrpb"):
            image = cv2.imread(str(path.parent / "map.pgm"), cv2.IMREAD_UNCHANGED)
            native_m = 0.05 if collection == "mrpb-5cm" else 0.1
            assert grid.size_m == pytest.approx((image.shape[1] * native_m, image.shape[0] * native_m))
            assert 10.0 <= grid.coverage_area_m2 <= 600.0, path
            assert grid.source == "ros-map" and grid.name == path.parent.name


@pytest.mark.parametrize("collection", ["houseexpo", "houseexpo-json"])
def test_houseexpo_walls_are_closed(data_root, collection):
    """No free cell touches unknown space or the map border, not even diagonally: walls enclose the house."""
    for path in list_collection(collection, data_root):
        grid = load_cached(path)
        padded = np.pad(grid.cells, 1, constant_values=UNKNOWN)
        free = padded == FREE
        unknown = padded == UNKNOWN
        near_unknown = cv2.dilate(unknown.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        assert not (free & near_unknown).any(), path
        assert not (grid.coverage[[0, -1], :].any() or grid.coverage[:, [0, -1]].any()), path


def test_houseexpo_png_native_cells_follow_the_image(data_root):
    for path in list_collection("houseexpo", data_root)[::10]:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        grid = load_map(path, resolution_m=None)
        assert grid.resolution_m == 0.01 and grid.shape == image.shape
        np.testing.assert_array_equal(np.flipud(grid.free_mask), image == 255)  # flipped to y-up
        outside = np.flipud(image == 0)
        # Exact distance (px = 0.01 m) from each outside pixel to the inside; walls are the 0.1 m band.
        distance_px = cv2.distanceTransform(outside.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        assert np.all(grid.cells[outside & (distance_px <= 9.5)] == OCCUPIED)
        assert np.all(grid.cells[outside & (distance_px > 10.5)] == UNKNOWN)


def _polygon_area_m2(verts: np.ndarray) -> float:
    x, y = verts[:, 0], verts[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def test_houseexpo_json_free_area_matches_the_outline_area(data_root):
    for path in list_collection("houseexpo-json", data_root):
        verts = np.asarray(json.loads(path.read_text())["verts"], dtype=float)
        native = load_map(path, resolution_m=None)
        assert native.resolution_m == 0.01
        free_m2 = native.free_mask.sum() * 1e-4
        assert free_m2 == pytest.approx(_polygon_area_m2(verts), rel=0.015), path
        coarse = load_cached(path)
        assert coarse.coverage_area_m2 < free_m2  # walls eat border cells when coarsened, never add free space
        # The grid keeps the JSON's metres: the outline's bounding box lies inside the map, 0.25-0.3 m from its edges.
        (x_min, y_min), (x_max, y_max) = verts.min(axis=0), verts.max(axis=0)
        for grid in (native, coarse):
            width_m, height_m = grid.size_m
            x0, y0 = grid.origin_m
            assert 0.25 - 1e-9 <= x_min - x0 <= 0.3 + 1e-9 and 0.25 - 1e-9 <= y_min - y0 <= 0.3 + 1e-9
            assert 0.25 - 1e-9 <= x0 + width_m - x_max <= 0.4 + 1e-9 and 0.25 - 1e-9 <= y0 + height_m - y_max <= 0.4 + 1e-9


@pytest.mark.parametrize("collection", ["mrpb", "mrpb-5cm"])
def test_mrpb_cells_follow_map_server_thresholds(data_root, collection):
    for path in list_collection(collection, data_root):
        image = cv2.imread(str(path.parent / "map.pgm"), cv2.IMREAD_UNCHANGED)
        assert set(np.unique(image).tolist()) <= {0, 205, 254}
        grid = load_cached(path, None)
        expected = np.select([image == 254, image == 205], [FREE, UNKNOWN], OCCUPIED).astype(np.uint8)
        np.testing.assert_array_equal(grid.cells, expected)


@pytest.mark.parametrize("collection", ["mrpb", "mrpb-5cm"])
@pytest.mark.parametrize("resolution_m", [None, 0.1])
def test_every_mrpb_start_pose_lies_on_a_free_cell_in_coverage(data_root, collection, resolution_m):
    """All 13 published start poses (config.txt of the 10 cm worlds, shared by the 5 cm maps) are valid as published."""
    counts = {}
    for path in list_collection(collection, data_root):
        grid = load_cached(path, resolution_m)
        counts[grid.name] = len(grid.start_poses)
        for pose in start_poses(grid):
            r, c = grid.cell_of(pose.x_m, pose.y_m)
            assert grid.cells[r, c] == FREE and grid.coverage[r, c], (path, pose)
            grid.validate_pose(pose, clearance_m=0.3)  # measured: every pose has >= 0.4 m
    expected = dict(MRPB_START_COUNTS, **({"empty_world": 0} if collection == "mrpb-5cm" else {}))
    assert counts == expected


def test_mrpb_exterior_is_open_but_coverage_stays_inside_the_walls_box(data_root):
    """Data quirk: 4 of 5 MRPB worlds have doors to a free outside that runs to the image border."""
    for path in list_collection("mrpb", data_root) + list_collection("mrpb-5cm", data_root):
        grid = load_cached(path)
        seeds = [grid.cell_of(p.x_m, p.y_m) for p in grid.start_poses]
        flood = components_containing(grid.free_mask, seeds)
        reaches_border = flood[[0, -1], :].any() or flood[:, [0, -1]].any()
        assert reaches_border == (grid.name in MRPB_OPEN_WORLDS), path
        assert not (grid.coverage & ~walls_bounding_box(grid.cells)).any()
        assert not (grid.coverage[[0, -1], :].any() or grid.coverage[:, [0, -1]].any()), path
        closed = load_real(path, exterior="unknown")
        assert not (closed.coverage & ~grid.coverage).any()  # at 5 cm the box edge may close a few more 0.1 m cells
        assert closed.coverage_area_m2 == pytest.approx(grid.coverage_area_m2, rel=0.01)
        assert not (closed.free_mask & ~walls_bounding_box(closed.cells)).any()


def test_mrpb_5cm_maps_share_the_10cm_world_frame(data_root):
    for path in list_collection("mrpb-5cm", data_root):
        twin = data_root / "mrpb/10cm" / path.parent.name / "map.yaml"
        if not twin.is_file():
            continue
        fine, coarse = load_cached(path), load_cached(twin)
        assert fine.start_poses == coarse.start_poses
        # Resampled to 0.1 m, the 5 cm map's walls coincide with the 10 cm map's walls (the 5 cm map is a crop).
        rows, cols = np.nonzero(fine.occupied_mask)
        x, y = fine.cell_to_world(rows + 0.5, cols + 0.5)
        r, c = coarse.world_to_cell(x, y)
        agree = coarse.cells[r.astype(int), c.astype(int)] == OCCUPIED
        assert agree.mean() > 0.99, path
        assert fine.coverage_area_m2 == pytest.approx(coarse.coverage_area_m2, rel=0.02)
    assert load_map(data_root / "mrpb/5cm/room02/map.yaml").start_poses == ()  # no config.txt beside it
    room02 = next(g for g in load_collection("mrpb-5cm", data_root) if g.name == "room02")
    assert room02.start_poses == read_mrpb_start_poses(data_root / "mrpb/10cm/room02/config.txt")
    one = load_collection_map("mrpb-5cm", data_root / "mrpb/5cm/room02/map.yaml", data_root)
    assert one.start_poses == room02.start_poses


def test_read_mrpb_start_poses_parses_config_txt(data_root):
    poses = read_mrpb_start_poses(data_root / "mrpb/10cm/room02/config.txt")
    assert poses == (Pose(3.395, 6.140, 0.0), Pose(1.843, -5.211, 1.572), Pose(-1.989, 4.569, -1.570))


def native_map(path: Path, collection: str) -> OccupancyGrid:
    """The map at its own resolution; for the 70 HouseExpo PNGs only the cells (the rule of the loader, checked above), to save time."""
    if collection != "houseexpo":
        return load_real(path, resolution_m=None)
    inside = np.flipud(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) >= 128)
    return OccupancyGrid(cells_from_inside_mask(inside, 10.0), resolution_m=0.01)


@pytest.mark.parametrize("collection", MY_COLLECTIONS)
def test_resampling_to_01_never_opens_a_wall(data_root, collection):
    """Every corner of every occupied cell of the native map lies in an occupied cell of the 0.1 m map."""
    for path in list_collection(collection, data_root):
        native = native_map(path, collection)
        coarse = load_cached(path)
        rows, cols = np.nonzero(native.occupied_mask)
        for dr, dc in [(0.01, 0.01), (0.01, 0.99), (0.99, 0.01), (0.99, 0.99)]:
            x, y = native.cell_to_world(rows + dr, cols + dc)
            r, c = coarse.world_to_cell(x, y)
            r, c = np.floor(r).astype(int), np.floor(c).astype(int)
            assert r.min() >= 0 and c.min() >= 0 and r.max() < coarse.shape[0] and c.max() < coarse.shape[1]
            assert np.all(coarse.cells[r, c] == OCCUPIED), path


# ---------------------------------------------------------------------- writers and round trips
def assert_same_grid(loaded: OccupancyGrid, original: OccupancyGrid, coverage: bool = True, poses: bool = True) -> None:
    np.testing.assert_array_equal(loaded.cells, original.cells)
    assert loaded.resolution_m == original.resolution_m
    assert loaded.origin_m == original.origin_m
    if coverage:
        np.testing.assert_array_equal(loaded.coverage, original.coverage)
    if poses:
        assert loaded.start_poses == original.start_poses


def round_trip_maps(data_root: Path) -> list[OccupancyGrid]:
    maps = [
        load_cached(data_root / "mrpb/10cm/room02/map.yaml"),
        load_cached(data_root / "mrpb/5cm/office01add/map.yaml", None),
        load_cached(list_collection("houseexpo", data_root)[3]),
        load_cached(list_collection("houseexpo-json", data_root)[1]),
    ]
    return maps


@pytest.mark.parametrize("extension", [".npz", ".yaml", ".yml"])
def test_self_describing_formats_round_trip_identically(data_root, tmp_path, extension):
    for index, grid in enumerate(round_trip_maps(data_root)):
        saved = save_map(grid, tmp_path / f"map{index}{extension}")
        loaded = load_map(saved, resolution_m=grid.resolution_m)
        assert_same_grid(loaded, grid)
        if extension == ".npz":
            assert (loaded.name, loaded.source) == (grid.name, grid.source)
    if extension != ".npz":
        assert (tmp_path / "map0.pgm").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp file left behind


@pytest.mark.parametrize("extension", [".npy", ".png", ".pgm"])
def test_plain_rasters_round_trip_cells(data_root, tmp_path, extension):
    for index, grid in enumerate(round_trip_maps(data_root)):
        saved = save_map(grid, tmp_path / f"map{index}{extension}")
        loaded = load_map(saved, resolution_m=None, source_resolution_m=grid.resolution_m, origin_m=grid.origin_m)
        assert_same_grid(loaded, grid, coverage=not grid.start_poses, poses=False)


def test_kth_maps_round_trip_through_the_archive_and_ros_yaml(data_root, tmp_path):
    for path in (data_root / "kth/grids/50052750", list_collection("kth-xml", data_root)[0]):
        grid = load_map(path)
        assert grid.source in ("kth-grid", "kth-xml")
        assert_same_grid(load_map(save_map(grid, tmp_path / "kth.npz")), grid)
        assert_same_grid(load_map(save_map(grid, tmp_path / "kth.yaml")), grid, coverage=False)


def test_archive_keeps_an_arbitrary_coverage_name_and_poses(tmp_path):
    cells = np.zeros((20, 30), dtype=np.uint8)
    cells[5, :] = OCCUPIED
    coverage = np.zeros_like(cells, dtype=bool)
    coverage[10:15, 3:7] = True
    grid = OccupancyGrid(cells, 0.25, (1.5, -2.25), "odd", "procedural", coverage, (Pose(1.6, -2.1, 0.3),))
    loaded = load_map(save_map(grid, tmp_path / "odd.npz"), resolution_m=0.25)
    assert_same_grid(loaded, grid)
    assert (loaded.name, loaded.source) == ("odd", "procedural")
    halved = load_map(tmp_path / "odd.npz", resolution_m=0.125)  # upsampled, the saved coverage carried over
    assert halved.coverage_area_m2 == pytest.approx(grid.coverage_area_m2)


def test_save_map_overwrites_atomically_and_rejects_unknown_extensions(tmp_path):
    grid = OccupancyGrid(np.zeros((4, 4), dtype=np.uint8), 0.1)
    target = tmp_path / "m.npy"
    target.write_bytes(b"old")
    save_map(grid, target)
    assert np.load(target).shape == (4, 4)
    with pytest.raises(MapFormatError, match=r"\.bmp.*writable"):
        save_map(grid, tmp_path / "m.bmp")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npy"]


# ---------------------------------------------------------------------- dispatcher options
def test_houseexpo_png_outside_its_folder(data_root, tmp_path):
    original = list_collection("houseexpo", data_root)[0]
    copy = tmp_path / original.name
    shutil.copy(original, copy)
    with pytest.raises(MapFormatError, match="source_resolution_m"):
        load_map(copy)
    assert_same_grid(load_map(copy, map_format="houseexpo-png"), load_cached(original))
    plain = load_map(copy, source_resolution_m=0.01)
    assert plain.source == "raster" and plain.resolution_m == 0.1
    assert not plain.unknown_mask.any()  # ROS thresholds: the 0-valued outside is occupied, not unknown
    assert plain.coverage_area_m2 == pytest.approx(load_cached(original).coverage_area_m2, rel=0.2)


def test_ros_yaml_with_origin_yaw_is_refused_unless_ignored(data_root, tmp_path):
    source = data_root / "mrpb/10cm/track"
    text = (source / "map.yaml").read_text().replace("0.000000]", "0.5]")
    shutil.copy(source / "map.pgm", tmp_path / "map.pgm")
    (tmp_path / "map.yaml").write_text(text)
    with pytest.raises(MapFormatError, match="origin yaw 0.5"):
        load_map(tmp_path / "map.yaml")
    assert_same_grid(load_map(tmp_path / "map.yaml", ignore_origin_yaw=True), load_cached(source / "map.yaml"), coverage=False, poses=False)


def _synthetic_ros_map(folder: Path, pixels: np.ndarray, **fields) -> Path:
    cv2.imwrite(str(folder / "m.pgm"), pixels)
    doc = {"image": "m.pgm", "resolution": 0.1, "origin": [0.0, 0.0, 0.0], "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
    doc.update(fields)
    (folder / "m.yaml").write_text(json.dumps(doc))  # JSON is valid YAML
    return folder / "m.yaml"


def test_ros_thresholds_negate_and_modes_follow_map_server(tmp_path):
    # p = (255 - v) / 255: 0 -> 1.0, 89 -> 0.651, 90 -> 0.647, 204 -> 0.2, 205 -> 0.196, 206 -> 0.192, 254 -> 0.004
    values = np.array([[0, 89, 90, 204, 205, 206, 254, 254]], dtype=np.uint8).repeat(3, axis=0)
    occ, unk, free = OCCUPIED, UNKNOWN, FREE
    expected = np.array([occ, occ, unk, unk, unk, free, free, free], dtype=np.uint8)
    grid = load_map(_synthetic_ros_map(tmp_path, values), resolution_m=None)
    np.testing.assert_array_equal(grid.cells[0], expected)
    negated = load_map(_synthetic_ros_map(tmp_path, 255 - values, negate=1), resolution_m=None)
    np.testing.assert_array_equal(negated.cells[0], expected)
    scale = load_map(_synthetic_ros_map(tmp_path, values, mode="scale"), resolution_m=None)
    np.testing.assert_array_equal(scale.cells[0], expected)
    raw_values = np.array([[0, 10, 50, 100, 255, 0, 0, 0]], dtype=np.uint8).repeat(3, axis=0)
    raw = load_map(_synthetic_ros_map(tmp_path, raw_values, mode="raw"), resolution_m=None)
    np.testing.assert_array_equal(raw.cells[0], [free, free, unk, occ, unk, free, free, free])
    with pytest.raises(MapFormatError, match="mode"):
        load_map(_synthetic_ros_map(tmp_path, values, mode="fancy"))


def test_raster_npy_codes_and_probabilities(tmp_path):
    codes = np.zeros((6, 8), dtype=np.int64)
    codes[0, :] = 2
    codes[1, :] = 1
    np.save(tmp_path / "codes.npy", codes)
    grid = load_map(tmp_path / "codes.npy", resolution_m=None, source_resolution_m=0.2, origin_m=(1.0, 2.0))
    np.testing.assert_array_equal(grid.cells, codes.astype(np.uint8))
    assert grid.origin_m == (1.0, 2.0) and grid.resolution_m == 0.2
    probability = np.where(codes == 2, 0.9, np.where(codes == 1, np.nan, 0.05))
    np.save(tmp_path / "p.npy", probability)
    np.testing.assert_array_equal(load_map(tmp_path / "p.npy", None, source_resolution_m=0.2).cells, grid.cells)


# ---------------------------------------------------------------------- start poses
def test_random_free_pose_is_seeded_clear_and_in_coverage(data_root):
    grid = load_cached(data_root / "mrpb/10cm/room02/map.yaml")
    poses = [random_free_pose(grid, np.random.default_rng(42), clearance_m=0.3) for _ in range(2)]
    assert poses[0] == poses[1]
    rng = np.random.default_rng(0)
    for _ in range(50):
        pose = random_free_pose(grid, rng, clearance_m=0.3)
        grid.validate_pose(pose, clearance_m=0.3)
        assert grid.coverage[grid.cell_of(pose.x_m, pose.y_m)] and -math.pi <= pose.heading_rad < math.pi
    outside = [random_free_pose(grid, rng, clearance_m=0.3, within_coverage=False) for _ in range(50)]
    assert not all(grid.coverage[grid.cell_of(p.x_m, p.y_m)] for p in outside)  # the free exterior is 10x the house
    with pytest.raises(StartPoseError, match="no free cell of the coverage region has 5.00 m clearance"):
        random_free_pose(grid, rng, clearance_m=5.0)
    with pytest.raises(ConfigError, match="clearance_m"):
        random_free_pose(grid, rng, clearance_m=-1.0)
    with pytest.raises(StartPoseError, match="clearance"):
        start_poses(grid, clearance_m=2.0)
