"""Loader for the KTH campus XML floor plans (Aydemir, Jensfelt, Folkesson 2012).

A file holds ``<floor FloorName>`` with ``<Scale PixelDistance RealDistance>`` and
``<space name type>`` elements, each with a ``<contour>`` of ``<linesegment x1 y1 x2 y2
type="Wall|Portal|Window" target>``; metres = px * RealDistance / PixelDistance. The
drawing's y grows downward like an image (the MapEx grids are the same drawings with
the same orientation), so the world frame used here is ``x_m = x_px * m_per_px`` and
``y_m = -y_px * m_per_px``.

Rasterisation (directly at the target resolution, OpenCV; cells whose centre is inside):

1. Every space's contour is filled, loop by loop (a contour that breaks off starts a new
   loop; the edge closing an open loop is a wall): the interiors are the free space.
2. A *passage* is made for every portal: the convex hull of the portal segment and the
   nearest reciprocal portal of its target space, when that one lies within
   :data:`MAX_PORTAL_GAP_M` (the drawings leave the real wall's thickness as a gap
   between neighbouring contours); otherwise the portal thickened across the gap to the
   target's contour, when that lies within :data:`MAX_WALL_GAP_M`. A portal into a space
   without geometry (the files list some spaces by name only), or far from its target,
   is drawn as a wall: a closed door.
3. The building = interiors and passages, morphologically closed so that gaps narrower
   than :data:`MAX_WALL_GAP_M` between neighbouring spaces are solid wall, plus a band
   around each passage (its door jambs): all OCCUPIED. Everything outside the building
   is UNKNOWN (non-traversable).
4. Wall and Window segments are drawn OCCUPIED, ``wall_thickness_m`` thick with square
   caps; then the passages are opened (FREE), so a robot and a lidar beam go through a
   portal from one space into the next, and free space never touches unknown space.

The coverage region is the largest 4-connected component of free cells: some plans
hold parts with no portal between them (wings reached from another floor, mirrored
flats), and a region the robot cannot reach from its start must not count.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, components_containing
from senseexpo_gym.errors import MapFormatError, MapNotFoundError
from senseexpo_gym.loaders._raster import (
    draw_thick_segments,
    fill_convex_polygon,
    fill_convex_polygons,
    fill_polygon,
    require_positive_m,
    segment_rectangles,
)

SOURCE = "kth-xml"
MAX_PORTAL_GAP_M = 1.0  # a reciprocal portal farther than this (midpoint to midpoint) is not the same doorway
MAX_WALL_GAP_M = 0.6  # gaps between neighbouring spaces narrower than this are wall, not outside
CONTOUR_JOIN_TOLERANCE_M = 0.01  # segment ends closer than this are the same contour vertex
_WALL_TYPES = ("Wall", "Window")
_PORTAL_TYPE = "Portal"
_SEGMENT_FIELDS = ("x1", "y1", "x2", "y2")


@dataclass(frozen=True, eq=False)
class KthSpace:
    """One room or corridor of a floor plan, in drawing metres (x right, y down).

    Attributes:
        name: the space's id, e.g. ``"A0043034_K002"``.
        space_type: the Swedish room label (``"KONTOR"``, ``"KORRIDOR"``, ...), possibly empty.
        segments_m: (S, 4) every contour segment ``(x1, y1, x2, y2)`` in file order.
        loops_m: the contour split into closed polygons, each (N, 2) vertices: a new loop
            starts wherever a segment does not begin where the previous one ended (some
            contours are traced twice or in pieces; filling each loop separately keeps an
            even-odd fill from cancelling them out).
        walls_m: (W, 4) Wall and Window segments ``(x1, y1, x2, y2)``, plus the edge that
            closes each loop whose last vertex is not its first (the fill closes it, so does a wall).
        portals_m: (P, 4) Portal segments.
        portal_targets: the target space name of each portal.
    """

    name: str
    space_type: str
    segments_m: np.ndarray
    loops_m: tuple[np.ndarray, ...]
    walls_m: np.ndarray
    portals_m: np.ndarray
    portal_targets: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class KthFloorPlan:
    """A parsed KTH XML floor plan: its spaces in drawing metres and where it came from."""

    name: str
    building: str
    metres_per_px: float
    spaces: tuple[KthSpace, ...]
    path: Path

    def bounds_m(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of every contour vertex, drawing metres."""
        points = np.concatenate([space.segments_m.reshape(-1, 2) for space in self.spaces])
        x_min, y_min = points.min(axis=0)
        x_max, y_max = points.max(axis=0)
        return float(x_min), float(y_min), float(x_max), float(y_max)


# ---------------------------------------------------------------------------- parsing
def _positive_float(element: ET.Element, field: str, path: Path) -> float:
    raw = element.get(field)
    try:
        value = float(raw)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise MapFormatError(f"{path}: <{element.tag}> field {field!r} must be a number, got {raw!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise MapFormatError(f"{path}: <{element.tag}> field {field!r} must be a positive number, got {raw!r}")
    return value


def _contour_loops_m(segments_m: np.ndarray) -> tuple[np.ndarray, ...]:
    """Split a contour's (S, 4) segments into chains of consecutive, touching segments (polygon vertices)."""
    starts, ends = segments_m[:, :2], segments_m[:, 2:]
    breaks = np.flatnonzero(np.hypot(*(starts[1:] - ends[:-1]).T) > CONTOUR_JOIN_TOLERANCE_M) + 1
    chains = np.split(np.arange(len(segments_m)), breaks)
    if len(chains) > 1 and np.hypot(*(starts[0] - ends[-1])) <= CONTOUR_JOIN_TOLERANCE_M:
        chains = [np.concatenate([chains[-1], chains[0]])] + chains[1:-1]  # the file's first chain continues its last
    return tuple(np.vstack([starts[chain], ends[chain[-1]]]) for chain in chains)


def _parse_space(element: ET.Element, metres_per_px: float, path: Path) -> KthSpace | None:
    """One ``<space>``; ``None`` for a space without line segments (the files list some by name only)."""
    name = element.get("name") or ""
    segments = element.findall("./contour/linesegment")
    if not segments:
        return None
    coords = np.empty((len(segments), 4), dtype=np.float64)
    types: list[str] = []
    targets: list[str] = []
    for i, segment in enumerate(segments):
        for j, field in enumerate(_SEGMENT_FIELDS):
            raw = segment.get(field)
            try:
                coords[i, j] = float(raw)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise MapFormatError(f"{path}: space {name!r} linesegment {i}: field {field!r} must be a number, got {raw!r}") from None
        kind = segment.get("type")
        if kind not in _WALL_TYPES and kind != _PORTAL_TYPE:
            raise MapFormatError(f"{path}: space {name!r} linesegment {i}: field 'type' must be Wall, Window or Portal, got {kind!r}")
        types.append(kind)
        targets.append(segment.get("target") or "")
    if not np.isfinite(coords).all():
        raise MapFormatError(f"{path}: space {name!r}: a linesegment coordinate is not finite")
    coords *= metres_per_px
    is_portal = np.array([kind == _PORTAL_TYPE for kind in types])
    loops_m = _contour_loops_m(coords)
    closing_edges_m = [np.concatenate([loop[-1], loop[0]]) for loop in loops_m if np.hypot(*(loop[-1] - loop[0])) > CONTOUR_JOIN_TOLERANCE_M]
    return KthSpace(
        name=name,
        space_type=element.get("type") or "",
        segments_m=coords,
        loops_m=loops_m,
        walls_m=np.concatenate([coords[~is_portal], np.array(closing_edges_m).reshape(-1, 4)]),
        portals_m=coords[is_portal],
        portal_targets=tuple(t for t, p in zip(targets, is_portal) if p),
    )


def parse_kth_floor_plan(path: str | Path) -> KthFloorPlan:
    """Read a KTH XML floor plan into drawing-metre geometry; raises on a missing or malformed file."""
    path = Path(path)
    if path.is_dir():
        raise MapFormatError(f"{path}: is a folder; expected a KTH XML floor-plan file")
    if not path.is_file():
        raise MapNotFoundError(f"KTH XML floor plan not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, LookupError, UnicodeError) as error:  # LookupError: unknown encoding in the declaration
        raise MapFormatError(f"{path}: malformed XML ({error})") from None
    if root.tag != "floor":
        raise MapFormatError(f"{path}: root element must be <floor>, got <{root.tag}>")
    scale = root.find("Scale")
    if scale is None:
        raise MapFormatError(f"{path}: missing <Scale PixelDistance RealDistance> element")
    metres_per_px = _positive_float(scale, "RealDistance", path) / _positive_float(scale, "PixelDistance", path)
    spaces = tuple(s for s in (_parse_space(e, metres_per_px, path) for e in root.iter("space")) if s is not None)
    if not spaces:
        raise MapFormatError(f"{path}: no <space> with a <contour> of line segments")
    return KthFloorPlan(
        name=root.get("FloorName") or path.stem,
        building=root.get("BuildingName") or "",
        metres_per_px=metres_per_px,
        spaces=spaces,
        path=path,
    )


# ---------------------------------------------------------------------------- rasterisation
def _distance_to_segments_m(points_m: np.ndarray, segments_m: np.ndarray) -> np.ndarray:
    """Distance from each of (N, 2) points to the nearest of (S, 4) segments."""
    a, b = segments_m[None, :, :2], segments_m[None, :, 2:]
    ab = b - a
    t = np.clip(((points_m[:, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    nearest = a + ab * t[..., None]
    return np.hypot(*(nearest - points_m[:, None]).transpose(2, 0, 1)).min(axis=1)


@dataclass(frozen=True, eq=False)
class _Doorways:
    """How the portals of a plan are drawn, in drawing metres."""

    hulls_m: list[np.ndarray]  # convex hull of each reciprocal portal pair, vertices in hull order
    openings_m: np.ndarray  # (N, 4) portal segments opened across the wall ...
    openings_across_m: np.ndarray  # (N,) ... this thick
    closed_m: np.ndarray  # (M, 4) portals that lead nowhere: drawn as walls


def _plan_doorways(plan: KthFloorPlan, wall_thickness_m: float, resolution_m: float) -> _Doorways:
    """Decide, for every portal, which doorway opens it (or that it stays closed).

    A portal opens when its target space has a reciprocal portal within
    :data:`MAX_PORTAL_GAP_M` (the doorway is the hull of both, plus the portal opened
    across its own wall) or, failing that, when the target's contour lies within
    :data:`MAX_WALL_GAP_M` (the portal is opened across that gap). A portal into a space
    without geometry, or far from it, stays a wall.
    """
    by_name = {space.name: space for space in plan.spaces}
    hulls: list[np.ndarray] = []
    openings: list[np.ndarray] = []
    across: list[float] = []
    closed: list[np.ndarray] = []
    for space in plan.spaces:
        for portal, target_name in zip(space.portals_m, space.portal_targets):
            target = by_name.get(target_name)
            if target is None:
                closed.append(portal)
                continue
            ends = portal.reshape(2, 2)
            mid = ends.mean(axis=0)
            reciprocal = target.portals_m[[t == space.name for t in target.portal_targets]]
            if len(reciprocal):
                gaps = np.hypot(*((reciprocal[:, :2] + reciprocal[:, 2:]) / 2 - mid).T)
                if gaps.min() <= MAX_PORTAL_GAP_M:
                    partner = reciprocal[int(np.argmin(gaps))].reshape(2, 2)
                    hull = cv2.convexHull(np.concatenate([ends, partner]).astype(np.float32))
                    hulls.append(hull.reshape(-1, 2).astype(np.float64))
                    openings.append(portal)
                    across.append(wall_thickness_m + 2 * resolution_m)
                    continue
            gap_m = float(_distance_to_segments_m(np.vstack([ends, mid]), target.segments_m).max())
            if gap_m <= MAX_WALL_GAP_M:
                openings.append(portal)
                across.append(2 * max(gap_m, wall_thickness_m / 2) + 2 * resolution_m)
            else:
                closed.append(portal)
    return _Doorways(
        hulls_m=hulls,
        openings_m=np.array(openings, dtype=np.float64).reshape(-1, 4),
        openings_across_m=np.array(across, dtype=np.float64),
        closed_m=np.array(closed, dtype=np.float64).reshape(-1, 4),
    )


def rasterize_kth_floor_plan(plan: KthFloorPlan, resolution_m: float = 0.1, wall_thickness_m: float = 0.15) -> OccupancyGrid:
    """Draw a parsed floor plan as an :class:`OccupancyGrid` (see the module docstring for the rules)."""
    resolution_m = require_positive_m(resolution_m, "resolution_m", plan.path)
    wall_thickness_m = require_positive_m(wall_thickness_m, "wall_thickness_m", plan.path)
    margin_m = MAX_WALL_GAP_M + wall_thickness_m + 4 * resolution_m  # room for passages and their jambs
    x_min, y_min, x_max, y_max = plan.bounds_m()
    x0_m = math.floor((x_min - margin_m) / resolution_m) * resolution_m
    y0_m = math.floor((y_min - margin_m) / resolution_m) * resolution_m  # top edge (drawing y grows down)
    width = int(math.ceil((x_max + margin_m - x0_m) / resolution_m))
    height = int(math.ceil((y_max + margin_m - y0_m) / resolution_m))
    offset_m = np.array([x0_m, y0_m])

    def to_cells(points_m: np.ndarray) -> np.ndarray:  # drawing metres -> continuous (col, row)
        return (np.asarray(points_m).reshape(-1, 2) - offset_m) / resolution_m

    interior = np.zeros((height, width), dtype=np.uint8)
    for space in plan.spaces:
        for loop_m in space.loops_m:
            fill_polygon(interior, to_cells(loop_m), 1)
    doorways = _plan_doorways(plan, wall_thickness_m, resolution_m)
    passages = np.zeros_like(interior)
    for hull_m in doorways.hulls_m:
        fill_convex_polygon(passages, to_cells(hull_m), 1)
    openings_cells = to_cells(doorways.openings_m).reshape(-1, 4)
    fill_convex_polygons(passages, segment_rectangles(openings_cells, doorways.openings_across_m / resolution_m, 0.0), 1)
    gap_cells = 2 * int(math.ceil(MAX_WALL_GAP_M / 2 / resolution_m)) + 1
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (gap_cells, gap_cells))
    building = cv2.morphologyEx(interior | passages, cv2.MORPH_CLOSE, kernel)
    jamb_cells = 2 * int(math.ceil(wall_thickness_m / 2 / resolution_m)) + 3
    building = (building | cv2.dilate(passages, np.ones((jamb_cells, jamb_cells), np.uint8))).astype(bool)

    cells = np.full((height, width), UNKNOWN, dtype=np.uint8)
    cells[building] = OCCUPIED
    cells[interior.astype(bool)] = FREE
    walls_m = np.concatenate([space.walls_m for space in plan.spaces] + [doorways.closed_m])
    draw_thick_segments(cells, to_cells(walls_m).reshape(-1, 4), wall_thickness_m / resolution_m, int(OCCUPIED))
    cells[passages.astype(bool)] = FREE

    coverage = components_containing(cells == FREE, [])
    return OccupancyGrid(
        cells=cells,
        resolution_m=resolution_m,
        origin_m=(x0_m, -(y0_m + height * resolution_m)),
        name=plan.name,
        source=SOURCE,
        coverage=coverage,
    )


def load_kth_xml(path: str | Path, resolution_m: float = 0.1, wall_thickness_m: float = 0.15) -> OccupancyGrid:
    """Load a KTH XML floor plan as an occupancy grid: spaces free, walls drawn, portals open, outside unknown."""
    return rasterize_kth_floor_plan(parse_kth_floor_plan(path), resolution_m, wall_thickness_m)
