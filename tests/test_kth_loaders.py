"""The KTH loaders on the real data: MapEx grids (``kth/grids``) and XML floor plans (``kth/xml``)."""

from __future__ import annotations

import math
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from senseexpo_gym.core.grid import FREE, OCCUPIED, OccupancyGrid, components_containing
from senseexpo_gym.errors import ConfigError, MapFormatError, MapNotFoundError, StartPoseError
from senseexpo_gym.loaders.kth_grid import load_kth_grid
from senseexpo_gym.loaders.kth_xml import load_kth_xml, parse_kth_floor_plan, rasterize_kth_floor_plan

GRID_FLOOR_COUNT = 11
XML_FILE_COUNT = 169
PUBLISHED_START_POSE_COUNT = 16
PLACEHOLDER_XML = "A0043003/50045944.xml"  # Scale -1/-1 and 101 spaces without a single line segment
SMALL_FLOOR = "50052751"


# ---------------------------------------------------------------------------- helpers
def _grid_dirs(data_root: Path) -> list[Path]:
    return sorted(p.parent for p in (data_root / "kth" / "grids").glob("*/occ_map.npy"))


def _published_start_cells(data_root: Path) -> dict[str, list[tuple[int, int]]]:
    """``start_poses.txt`` read here independently of the loader: map_id -> [(row, col)]."""
    cells: dict[str, list[tuple[int, int]]] = {}
    for line in (data_root / "kth" / "grids" / "start_poses.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            map_id, row, col = line.split()
            cells.setdefault(map_id, []).append((int(row), int(col)))
    return cells


def _touches_unknown(grid: OccupancyGrid, region: np.ndarray) -> int:
    """How many cells of ``region`` have a 4-neighbour that is UNKNOWN."""
    unknown = grid.unknown_mask
    near = np.zeros_like(unknown)
    near[1:] |= unknown[:-1]
    near[:-1] |= unknown[1:]
    near[:, 1:] |= unknown[:, :-1]
    near[:, :-1] |= unknown[:, 1:]
    return int((region & near).sum())


def _on_border(mask: np.ndarray) -> int:
    return int(mask[0].sum() + mask[-1].sum() + mask[1:-1, 0].sum() + mask[1:-1, -1].sum())


def _block_max(mask: np.ndarray, factor: int) -> np.ndarray:
    """Max-pool by ``factor`` from the top-left, padding the trailing rows/columns (MapEx's block_reduce)."""
    h, w = mask.shape
    padded = np.pad(mask, ((0, -h % factor), (0, -w % factor)))
    return padded.reshape(padded.shape[0] // factor, factor, padded.shape[1] // factor, factor).max(axis=(1, 3))


def _best_overlap_shift(fixed: np.ndarray, moving: np.ndarray) -> tuple[int, int, int]:
    """Integer shift (d_row, d_col) putting ``moving`` on ``fixed`` with the most overlapping True cells (FFT)."""
    h = cv2.getOptimalDFTSize(fixed.shape[0] + moving.shape[0])
    w = cv2.getOptimalDFTSize(fixed.shape[1] + moving.shape[1])
    spectrum = np.fft.rfft2(fixed.astype(np.float32), s=(h, w)) * np.conj(np.fft.rfft2(moving.astype(np.float32), s=(h, w)))
    correlation = np.fft.irfft2(spectrum, s=(h, w))
    r, c = np.unravel_index(int(np.argmax(correlation)), correlation.shape)
    return (r if r < fixed.shape[0] else r - h), (c if c < fixed.shape[1] else c - w), int(round(correlation[r, c]))


def _iou_after_shift(fixed: np.ndarray, moving: np.ndarray, d_row: int, d_col: int) -> float:
    top, left = min(0, d_row), min(0, d_col)
    h = max(fixed.shape[0], moving.shape[0] + d_row) - top
    w = max(fixed.shape[1], moving.shape[1] + d_col) - left
    a = np.zeros((h, w), bool)
    b = np.zeros((h, w), bool)
    a[-top : -top + fixed.shape[0], -left : -left + fixed.shape[1]] = fixed
    b[d_row - top : d_row - top + moving.shape[0], d_col - left : d_col - left + moving.shape[1]] = moving
    return float((a & b).sum() / (a | b).sum())


def _align(fixed: np.ndarray, moving: np.ndarray) -> dict[str, tuple[float, int, int]]:
    """For each flip of ``moving`` (none, up-down, left-right): (IoU, d_row, d_col) at its best translation."""
    flips = {"none": moving, "up-down": moving[::-1], "left-right": moving[:, ::-1]}
    result = {}
    for name, flipped in flips.items():
        d_row, d_col, _ = _best_overlap_shift(fixed, flipped)
        result[name] = (_iou_after_shift(fixed, flipped, d_row, d_col), d_row, d_col)
    return result


# ---------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def grids(data_root: Path) -> dict[str, OccupancyGrid]:
    """Every MapEx floor at 0.1 m, by floor id."""
    return {d.name: load_kth_grid(d, 0.1) for d in _grid_dirs(data_root)}


@pytest.fixture(scope="module")
def grids_native(data_root: Path) -> dict[str, OccupancyGrid]:
    """Every MapEx floor at its native 0.05 m."""
    return {d.name: load_kth_grid(d, 0.05) for d in _grid_dirs(data_root)}


@pytest.fixture(scope="module")
def xml_paths(data_root: Path) -> list[Path]:
    return sorted((data_root / "kth" / "xml").glob("*/*.xml"))


@pytest.fixture(scope="module")
def xml_grids(xml_paths: list[Path]) -> dict[str, OccupancyGrid]:
    """Every loadable XML plan at 0.1 m, by 'building/file' (the placeholder file is left out)."""
    root = xml_paths[0].parents[1]
    return {p.relative_to(root).as_posix(): load_kth_xml(p) for p in xml_paths if p.relative_to(root).as_posix() != PLACEHOLDER_XML}


@pytest.fixture(scope="module")
def twin_xml_paths(data_root: Path, xml_paths: list[Path]) -> dict[str, Path]:
    """The XML plan of every MapEx floor (grids/50010535_PLAN1 <-> xml/A0043034/50010535_PLAN1.xml)."""
    by_stem = {p.stem: p for p in xml_paths}
    return {d.name: by_stem[d.name] for d in _grid_dirs(data_root)}


@pytest.fixture()
def small_floor_copy(data_root: Path, tmp_path: Path) -> Path:
    """A writable copy of one real floor folder (for the bad-input tests)."""
    floor = tmp_path / "grids" / SMALL_FLOOR
    floor.mkdir(parents=True)
    for name in ("occ_map.npy", "valid_space.npy"):
        shutil.copy(data_root / "kth" / "grids" / SMALL_FLOOR / name, floor / name)
    return floor


# ---------------------------------------------------------------------------- MapEx grids
def test_every_grid_floor_loads_with_a_plausible_size(data_root: Path, grids: dict[str, OccupancyGrid]) -> None:
    assert len(grids) == GRID_FLOOR_COUNT
    for name, grid in grids.items():
        occ = np.load(data_root / "kth" / "grids" / name / "occ_map.npy")
        assert grid.name == name and grid.source == "kth-grid" and grid.resolution_m == 0.1
        assert grid.shape == (math.ceil(occ.shape[0] / 2), math.ceil(occ.shape[1] / 2))  # MapEx's planning grid
        width_m, height_m = grid.size_m
        assert 10 < width_m < 200 and 10 < height_m < 200, (name, grid.size_m)
        assert grid.coverage_area_m2 > 300, (name, grid.coverage_area_m2)
        assert grid.coverage.sum() > 0.5 * grid.free_mask.sum(), name


def test_grid_start_poses_are_the_published_ones(data_root: Path, grids: dict[str, OccupancyGrid]) -> None:
    published = _published_start_cells(data_root)
    assert sum(len(v) for v in published.values()) == PUBLISHED_START_POSE_COUNT
    for name, grid in grids.items():
        cells = published.get(name, [])
        native_height = np.load(data_root / "kth" / "grids" / name / "occ_map.npy").shape[0]
        expected = [((c - 500 + 0.5) * 0.1, native_height * 0.05 - (r - 500 + 0.5) * 0.1) for r, c in cells]
        loaded = [(p.x_m, p.y_m) for p in grid.start_poses]
        assert np.allclose(np.reshape(loaded, (-1, 2)), np.reshape(expected, (-1, 2))) and len(loaded) == len(expected), name


@pytest.mark.parametrize("resolution_m", [0.1, 0.05])
def test_every_published_start_pose_lands_on_a_free_room_cell(data_root: Path, resolution_m: float, grids, grids_native) -> None:
    loaded = grids if resolution_m == 0.1 else grids_native
    published = _published_start_cells(data_root)
    checked = 0
    for name, cells in published.items():
        grid = loaded[name]
        raw_occ = np.load(data_root / "kth" / "grids" / name / "occ_map.npy")
        raw_valid = np.load(data_root / "kth" / "grids" / name / "valid_space.npy")
        for (row, col), pose in zip(cells, grid.start_poses):
            r, c = row - 500, col - 500  # MapEx cell -> its 2 x 2 block of native pixels
            assert np.all(raw_occ[2 * r : 2 * r + 2, 2 * c : 2 * c + 2] == 254), (name, row, col)
            assert np.all(raw_valid[2 * r : 2 * r + 2, 2 * c : 2 * c + 2] > 0), (name, row, col)
            assert grid.is_free_at(pose.x_m, pose.y_m), (name, row, col, resolution_m)
            assert grid.coverage[grid.cell_of(pose.x_m, pose.y_m)], (name, row, col, resolution_m)
            checked += 1
    assert checked == PUBLISHED_START_POSE_COUNT


def test_flood_fill_from_each_start_pose_stays_inside_the_building(data_root: Path, grids: dict[str, OccupancyGrid]) -> None:
    """At 0.1 m the free space reached from a start pose is sealed and is (almost all) room space."""
    for name, grid in grids.items():
        rooms = _block_max(np.load(data_root / "kth" / "grids" / name / "valid_space.npy") > 0, 2)
        for pose in grid.start_poses:
            reached = components_containing(grid.free_mask, [grid.cell_of(pose.x_m, pose.y_m)])
            assert reached.sum() > 1000
            assert _on_border(reached) == 0, name
            assert _touches_unknown(grid, reached) == 0, name  # never reaches the (unknown) exterior
            outside_rooms = (reached & ~rooms).sum() / reached.sum()  # seams between rooms, unlabelled halls
            assert outside_rooms < 0.1, (name, outside_rooms)


def test_grid_loader_keeps_every_room_cell_and_removes_only_the_exterior(data_root: Path, grids_native) -> None:
    for name, grid in grids_native.items():
        raw_free = np.load(data_root / "kth" / "grids" / name / "occ_map.npy") == 254
        raw_rooms = np.load(data_root / "kth" / "grids" / name / "valid_space.npy") > 0
        cells = grid.cells[: raw_free.shape[0], : raw_free.shape[1]]  # drop the odd-size padding
        assert np.array_equal(cells == OCCUPIED, ~raw_free), name
        assert np.all(cells[raw_free & raw_rooms] == FREE), name
        assert _on_border(grid.free_mask) == 0, name
    # 50037764_PLAN1's exterior reaches rooms through gaps in its outer wall: it must be gone
    grid = grids_native["50037764_PLAN1"]
    assert grid.unknown_mask.sum() * 0.05**2 > 300


def test_grid_coverage_is_the_room_space_reachable_from_the_start_poses(data_root: Path, grids: dict[str, OccupancyGrid]) -> None:
    for name, grid in grids.items():
        rooms = _block_max(np.load(data_root / "kth" / "grids" / name / "valid_space.npy") > 0, 2)
        seeds = [grid.cell_of(p.x_m, p.y_m) for p in grid.start_poses]
        reachable = components_containing(grid.free_mask, seeds)
        assert not np.any(grid.coverage & ~(reachable & rooms)), name
        if seeds:  # the published poses reach nearly every room of their floor
            assert grid.coverage.sum() > 0.95 * (grid.free_mask & rooms).sum(), name


def test_grid_loads_from_the_npy_path_and_with_an_explicit_pose_file(data_root: Path) -> None:
    floor = data_root / "kth" / "grids" / "50052750"
    from_folder = load_kth_grid(floor)
    from_file = load_kth_grid(floor / "occ_map.npy", start_poses_file=data_root / "kth" / "grids" / "start_poses.txt")
    assert np.array_equal(from_folder.cells, from_file.cells)
    assert from_folder.start_poses == from_file.start_poses and len(from_file.start_poses) == 4


def test_grid_bad_inputs_raise_clear_errors(small_floor_copy: Path, tmp_path: Path) -> None:
    floor = small_floor_copy
    assert load_kth_grid(floor).start_poses == ()  # no start_poses.txt next to the copy
    with pytest.raises(MapNotFoundError, match="nowhere"):
        load_kth_grid(tmp_path / "nowhere")
    with pytest.raises(MapNotFoundError, match="start_poses"):
        load_kth_grid(floor, start_poses_file=tmp_path / "start_poses.txt")
    with pytest.raises(ConfigError, match="resolution_m"):
        load_kth_grid(floor, resolution_m=0.0)

    occ = np.load(floor / "occ_map.npy")
    (floor.parent / "start_poses.txt").write_text(f"{SMALL_FLOOR} 515 515 9\n")
    with pytest.raises(MapFormatError, match="line 1"):
        load_kth_grid(floor)
    wall = np.argwhere(occ[::2, ::2] == 0)[0]
    (floor.parent / "start_poses.txt").write_text(f"# comment\n{SMALL_FLOOR} {wall[0] + 500} {wall[1] + 500}\n")
    with pytest.raises(StartPoseError, match="wall"):
        load_kth_grid(floor)
    (floor.parent / "start_poses.txt").write_text(f"{SMALL_FLOOR} 10 10\n")
    with pytest.raises(StartPoseError, match="off the map"):
        load_kth_grid(floor)
    (floor.parent / "start_poses.txt").unlink()

    np.save(floor / "occ_map.npy", occ.astype(np.float32))
    with pytest.raises(MapFormatError, match="occ_map.npy.*dtype"):
        load_kth_grid(floor)
    np.save(floor / "occ_map.npy", np.where(occ == 0, 100, occ).astype(np.uint8))
    with pytest.raises(MapFormatError, match="occ_map.npy.*100"):
        load_kth_grid(floor)
    np.save(floor / "occ_map.npy", np.stack([occ, occ]))
    with pytest.raises(MapFormatError, match="occ_map.npy.*2-D"):
        load_kth_grid(floor)
    (floor / "occ_map.npy").write_bytes(b"not a numpy file")
    with pytest.raises(MapFormatError, match="occ_map.npy"):
        load_kth_grid(floor)
    np.save(floor / "occ_map.npy", occ[:, :-4])
    with pytest.raises(MapFormatError, match="valid_space.npy.*shape"):
        load_kth_grid(floor)
    np.save(floor / "occ_map.npy", occ)
    (floor / "valid_space.npy").unlink()
    with pytest.raises(MapNotFoundError, match="valid_space.npy"):
        load_kth_grid(floor)


# ---------------------------------------------------------------------------- XML plans
def test_every_xml_plan_loads_except_the_geometry_free_placeholder(data_root: Path, xml_paths, xml_grids) -> None:
    assert len(xml_paths) == XML_FILE_COUNT
    assert len(xml_grids) == XML_FILE_COUNT - 1
    for key, grid in xml_grids.items():
        floor_name = ET.parse(data_root / "kth" / "xml" / key).getroot().get("FloorName")
        assert grid.name == floor_name and grid.source == "kth-xml" and grid.resolution_m == 0.1
        width_m, height_m = grid.size_m
        assert 3 < width_m < 200 and 3 < height_m < 200, (key, grid.size_m)
        assert grid.coverage_area_m2 > 10, (key, grid.coverage_area_m2)
    with pytest.raises(MapFormatError, match="50045944.xml.*Scale"):
        load_kth_xml(data_root / "kth" / "xml" / PLACEHOLDER_XML)


def test_xml_walls_are_closed(xml_grids: dict[str, OccupancyGrid]) -> None:
    """Free space never touches the outside (unknown) or the map border: a 4-connected flood fill stays inside."""
    leaks = {key: _touches_unknown(grid, grid.free_mask) for key, grid in xml_grids.items()}
    assert {k: v for k, v in leaks.items() if v} == {}
    assert all(_on_border(grid.free_mask) == 0 for grid in xml_grids.values())


def test_xml_walls_are_closed_at_native_resolution(twin_xml_paths: dict[str, Path]) -> None:
    for name, path in twin_xml_paths.items():
        grid = load_kth_xml(path, resolution_m=0.05)
        assert _touches_unknown(grid, grid.free_mask) == 0, name


def test_xml_coverage_is_one_connected_region(xml_grids: dict[str, OccupancyGrid]) -> None:
    for key, grid in xml_grids.items():
        assert np.array_equal(components_containing(grid.coverage, []), grid.coverage), key


def test_xml_portals_open_and_drawing_y_points_down(twin_xml_paths: dict[str, Path]) -> None:
    """The middle of every matched portal pair is free (a beam passes), and so are the XML's own centroids."""
    for name, path in twin_xml_paths.items():
        plan = parse_kth_floor_plan(path)
        grid = rasterize_kth_floor_plan(plan, 0.1)
        by_name = {s.name: s for s in plan.spaces}
        for space in plan.spaces:
            for portal, target in zip(space.portals_m, space.portal_targets):
                partner = by_name.get(target)
                if partner is None:
                    continue
                back = partner.portals_m[[t == space.name for t in partner.portal_targets]]
                if len(back) and np.hypot(*((back[:, :2] + back[:, 2:]) / 2 - (portal[:2] + portal[2:]) / 2).T).min() < 0.3:
                    x_m, y_m = (portal[:2] + portal[2:]) / 2
                    assert grid.is_free_at(x_m, -y_m), (name, space.name, target)
        root = ET.parse(path).getroot()
        centroids = [(float(c.get("x")), float(c.get("y"))) for c in root.iter("centroid")]
        inside = [grid.is_free_at(x * plan.metres_per_px, -y * plan.metres_per_px) for x, y in centroids]
        assert np.mean(inside) > 0.85, (name, np.mean(inside))


def test_xml_wall_thickness_is_configurable(twin_xml_paths: dict[str, Path]) -> None:
    plan = parse_kth_floor_plan(twin_xml_paths["50052750"])
    thin, thick = rasterize_kth_floor_plan(plan, 0.05, 0.1), rasterize_kth_floor_plan(plan, 0.05, 0.3)
    assert thick.free_mask.sum() < 0.95 * thin.free_mask.sum()
    with pytest.raises(ConfigError, match="wall_thickness_m"):
        rasterize_kth_floor_plan(plan, 0.1, -0.1)


_GOOD_SPACE = (
    '<space name="A" type="KONTOR"><contour>'
    '<linesegment x1="0" y1="0" x2="100" y2="0" type="Wall" target=""/>'
    '<linesegment x1="100" y1="0" x2="100" y2="100" type="Window" target=""/>'
    '<linesegment x1="100" y1="100" x2="0" y2="100" type="Wall" target=""/>'
    '<linesegment x1="0" y1="100" x2="0" y2="0" type="Wall" target=""/>'
    "</contour></space>"
)


_SCALE = '<Scale PixelDistance="100" RealDistance="5"/>'
_BAD_NUMBER_SPACE = _GOOD_SPACE.replace('x2="100" y2="0"', 'x2="1e" y2="0"')
_BAD_TYPE_SPACE = _GOOD_SPACE.replace("Window", "Door")


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('<floor FloorName="f">' + _SCALE + _GOOD_SPACE, "malformed XML"),
        ('<floor FloorName="f">' + _GOOD_SPACE + "</floor>", "Scale"),
        ('<floor FloorName="f"><Scale PixelDistance="0" RealDistance="5"/>' + _GOOD_SPACE + "</floor>", "PixelDistance"),
        ('<floor FloorName="f"><Scale PixelDistance="100" RealDistance="five"/>' + _GOOD_SPACE + "</floor>", "RealDistance"),
        ('<floor FloorName="f">' + _SCALE + '<space name="A"/></floor>', "no <space>"),
        ('<floor FloorName="f">' + _SCALE + _BAD_NUMBER_SPACE + "</floor>", "'x2'"),
        ('<floor FloorName="f">' + _SCALE + _BAD_TYPE_SPACE + "</floor>", "'type'"),
        ("<plan>" + _SCALE + _GOOD_SPACE + "</plan>", "<floor>"),
    ],
)
def test_xml_bad_files_raise_map_format_errors(tmp_path: Path, body: str, message: str) -> None:
    path = tmp_path / "bad.xml"
    path.write_text(body)
    with pytest.raises(MapFormatError, match=f"bad.xml.*{message}"):
        load_kth_xml(path)


def test_xml_minimal_plan_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "room.xml"
    path.write_text('<floor FloorName="room">' + _SCALE + _GOOD_SPACE + "</floor>")
    grid = load_kth_xml(path)  # a 5 m x 5 m room
    assert grid.name == "room" and 20 < grid.coverage_area_m2 < 25
    assert grid.is_free_at(2.5, -2.5) and not grid.is_free_at(2.5, 2.5)
    with pytest.raises(MapNotFoundError, match="absent.xml"):
        load_kth_xml(tmp_path / "absent.xml")


# ---------------------------------------------------------------------------- the two forms agree
def test_grid_and_xml_forms_of_each_floor_agree(data_root: Path, grids, twin_xml_paths) -> None:
    """After alignment (translation by FFT cross-correlation, flips checked) the room spaces overlap with IoU >= 0.8.

    MapEx drew the XML at its <Scale>, same orientation (drawing y down = row down), and
    cropped the picture to the drawing's bounding box (plus its own wall half-width).
    """
    assert set(twin_xml_paths) == set(grids)
    for name, grid in grids.items():
        plan = parse_kth_floor_plan(twin_xml_paths[name])
        xml_grid = rasterize_kth_floor_plan(plan, 0.1)
        fits = _align(grid.coverage, xml_grid.coverage)
        iou, d_row, d_col = fits["none"]
        print(f"{name}: coverage IoU {iou:.3f}; flipped up-down {fits['up-down'][0]:.3f}, left-right {fits['left-right'][0]:.3f}")
        assert iou >= 0.8, (name, iou)
        assert iou > max(fits["up-down"][0], fits["left-right"][0]) + 0.05, (name, fits)
        # the translation found is MapEx's crop: grid world = xml world + (-x_min, H * 0.05 + y_min)
        shift_x_m = grid.origin_m[0] - xml_grid.origin_m[0] + d_col * 0.1
        shift_y_m = grid.origin_m[1] - xml_grid.origin_m[1] + (grid.shape[0] - xml_grid.shape[0] - d_row) * 0.1
        x_min, y_min, _, _ = plan.bounds_m()
        native_height = np.load(data_root / "kth" / "grids" / name / "occ_map.npy").shape[0]
        assert shift_x_m == pytest.approx(-x_min, abs=0.3), name
        assert shift_y_m == pytest.approx(native_height * 0.05 + y_min, abs=0.3), name
