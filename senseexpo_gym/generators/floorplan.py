"""Seeded procedural indoor floor plans: the library's embedded default map source.

Two layouts, both built as a tiling of the building interior into axis-aligned spaces:

* ``"corridors"`` (KTH-like office floors): long double-loaded corridors, rooms off
  both sides, back-to-back room rows joined by cross corridors, optional rooms that
  cap a corridor's end.
* ``"rooms"`` (HouseExpo-like flats and houses): a binary space partition of the
  footprint into rooms, one door (sometimes a wide opening) across every split wall.

``"mixed"`` picks one of the two per seed. Walls are the gaps left between the carved
space interiors, so their thickness is exact; corner rooms may be left out of the
building (L/T-shaped outlines). Everything outside the exterior wall is UNKNOWN.
Rasterisation is numpy slicing only: a 60 m x 40 m floor at 0.1 m takes a few ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose, clearance_cells_map
from senseexpo_gym.errors import ConfigError

MIN_DOOR_WIDTH_M = 0.8  # a 0.2 m-radius robot passes with 0.2 m to spare
MIN_CORRIDOR_WIDTH_M = 1.0  # leaves a start pose with 0.5 m clearance
DOOR_JAMB_M = 0.2  # solid wall kept between a door and the corner of its wall
MAX_CELLS_PER_SIDE = 20_000
MAX_RESOLUTION_M = 0.5
LAYOUTS = ("corridors", "rooms", "mixed")

_WIDE_OPENING_PROBABILITY = 0.1  # "rooms" layout: a split wall gets an archway instead of a door
_WIDE_OPENING_MAX_M = 1.8
_CONNECTING_DOOR_PROBABILITY = 0.08  # "corridors" layout: extra door between neighbouring rooms
_END_ROOM_PROBABILITY = 0.35  # "corridors" layout: a room closes a corridor's end
_CLUTTER_SIZE_RANGE_M = (0.4, 1.8)
_MAX_NOTCHES = 2
_HALL_PROBABILITY = 0.2  # "corridors" layout: a stretch of back-to-back rows is one deep hall
_LARGE_ROOM_PROBABILITY = 0.25  # "corridors" layout: a stretch of an outer row allows rooms twice as wide
_CROSS_CORRIDOR_SPACING_M = 25.0  # about one inner cross corridor per this much corridor length


@dataclass(frozen=True)
class FloorPlanConfig:
    """Geometry of a procedural floor plan; every length is in metres.

    Attributes:
        width_m, height_m: size of the whole map (building plus the unknown margin).
        resolution_m: cell edge length (at most 0.5 m).
        wall_thickness_m: interior walls (rounded to whole cells, at least one).
        exterior_wall_thickness_m: the building's outer wall (rounded likewise).
        corridor_width_m: clear width of corridors and hallways (>= 1.0 m).
        min_room_size_m, max_room_size_m: range of a room's side, wall centre to wall centre (a few
            halls and living rooms exceed the maximum on purpose: up to 1.5x in "rooms", 3x in "corridors").
        door_width_m: clear width of a door (>= 0.8 m, so a 0.2 m-radius robot passes).
        clutter_density: target fraction of each room's floor covered by furniture boxes
            (0 = none, at most 0.5); boxes never close a passage narrower than a door.
        notch_probability: chance that each corner room is left out of the building.
        outside_margin_m: unknown band between the exterior wall and the map border.
        layout: ``"corridors"``, ``"rooms"`` or ``"mixed"`` (see the module docstring).
        name: prefix of the generated map's name (``f"{name}-{seed}"``).
    """

    width_m: float = 60.0
    height_m: float = 40.0
    resolution_m: float = 0.1
    wall_thickness_m: float = 0.2
    exterior_wall_thickness_m: float = 0.3
    corridor_width_m: float = 2.0
    min_room_size_m: float = 3.0
    max_room_size_m: float = 6.0
    door_width_m: float = 0.9
    clutter_density: float = 0.0
    notch_probability: float = 0.15
    outside_margin_m: float = 0.5
    layout: str = "corridors"
    name: str = "office"

    def __post_init__(self) -> None:
        _validate_config(self)

    @classmethod
    def preset(cls, name: str, **overrides) -> "FloorPlanConfig":
        """The named preset of :data:`FLOOR_PLAN_PRESETS`, with some fields replaced."""
        if name not in FLOOR_PLAN_PRESETS:
            raise ConfigError(f"unknown floor-plan preset {name!r}; choose one of {sorted(FLOOR_PLAN_PRESETS)}")
        try:
            return replace(FLOOR_PLAN_PRESETS[name], **overrides)
        except TypeError as exc:  # an unknown field name
            raise ConfigError(f"floor-plan preset {name!r}: {exc}") from None


def _validate_config(cfg: FloorPlanConfig) -> None:
    """Raise :class:`ConfigError` naming the first field whose value is out of range."""
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        if f.name in ("layout", "name"):
            if not isinstance(value, str) or not value:
                raise ConfigError(f"FloorPlanConfig.{f.name} must be a non-empty string, got {value!r}")
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"FloorPlanConfig.{f.name} must be a finite number, got {value!r}")

    def fail(field: str, why: str) -> None:
        raise ConfigError(f"FloorPlanConfig.{field}={getattr(cfg, field)!r}: {why}")

    res = cfg.resolution_m
    if not 0 < res <= MAX_RESOLUTION_M:
        fail("resolution_m", f"must be > 0 and <= {MAX_RESOLUTION_M} m")
    for side in ("width_m", "height_m"):
        if getattr(cfg, side) <= 0:
            fail(side, "must be > 0")
        if getattr(cfg, side) / res > MAX_CELLS_PER_SIDE:
            fail(side, f"gives more than {MAX_CELLS_PER_SIDE} cells at resolution_m={res}")
    if not 0 < cfg.wall_thickness_m <= 1.0:
        fail("wall_thickness_m", "must be > 0 and <= 1.0 m")
    if not 0 < cfg.exterior_wall_thickness_m <= 2.0:
        fail("exterior_wall_thickness_m", "must be > 0 and <= 2.0 m")
    if not MIN_CORRIDOR_WIDTH_M <= cfg.corridor_width_m <= 20.0:
        fail("corridor_width_m", f"must be between {MIN_CORRIDOR_WIDTH_M} m and 20 m")
    if cfg.min_room_size_m <= 0:
        fail("min_room_size_m", "must be > 0")
    if cfg.max_room_size_m < cfg.min_room_size_m:
        fail("max_room_size_m", f"must be >= min_room_size_m={cfg.min_room_size_m}")
    if cfg.door_width_m < MIN_DOOR_WIDTH_M:
        fail("door_width_m", f"must be >= {MIN_DOOR_WIDTH_M} m so a 0.2 m-radius robot passes")
    needed_m = cfg.door_width_m + 2 * DOOR_JAMB_M + cfg.wall_thickness_m
    if needed_m > cfg.min_room_size_m + 1e-9:
        fail("door_width_m", f"does not fit the smallest room: door + 2 x {DOOR_JAMB_M} m jambs + wall = "
             f"{needed_m:.2f} m > min_room_size_m={cfg.min_room_size_m}")
    door_cells = math.ceil(cfg.door_width_m / res - 1e-9) + 2 * max(1, round(DOOR_JAMB_M / res)) + max(1, round(cfg.wall_thickness_m / res))
    if door_cells > round(cfg.min_room_size_m / res):
        fail("resolution_m", f"too coarse: a door with its jambs and wall takes {door_cells} cells, "
             f"more than the smallest room (min_room_size_m={cfg.min_room_size_m})")
    if not 0.0 <= cfg.clutter_density <= 0.5:
        fail("clutter_density", "must be between 0 and 0.5")
    if not 0.0 <= cfg.notch_probability <= 1.0:
        fail("notch_probability", "must be between 0 and 1")
    if cfg.outside_margin_m < 0:
        fail("outside_margin_m", "must be >= 0")
    if cfg.layout not in LAYOUTS:
        fail("layout", f"must be one of {LAYOUTS}")
    shell_m = 2 * (cfg.outside_margin_m + cfg.exterior_wall_thickness_m)
    for side in ("width_m", "height_m"):
        if getattr(cfg, side) - shell_m < cfg.min_room_size_m:
            fail(side, f"too small for one room: minus the margin and exterior walls ({shell_m:.2f} m) "
                 f"it is under min_room_size_m={cfg.min_room_size_m}")


FLOOR_PLAN_PRESETS: dict[str, FloorPlanConfig] = {
    "flat": FloorPlanConfig(width_m=10.0, height_m=8.0, corridor_width_m=1.1, min_room_size_m=2.2,
                            max_room_size_m=4.5, notch_probability=0.3, layout="rooms", name="flat"),
    "house": FloorPlanConfig(width_m=15.0, height_m=12.0, corridor_width_m=1.2, min_room_size_m=2.5,
                             max_room_size_m=5.5, notch_probability=0.3, layout="mixed", name="house"),
    "office": FloorPlanConfig(),
}
"""The named presets: a ~10 x 8 m flat, a ~15 x 12 m house, a ~60 x 40 m office floor."""


# ---------------------------------------------------------------------- layout model
@dataclass(slots=True)
class _Space:
    """One tile of the interior, in cells of the working frame: x = column, y = row; ends exclusive."""

    x0: int
    y0: int
    x1: int
    y1: int
    kind: str  # "room" | "corridor" | "void"


@dataclass(slots=True)
class _Door:
    """An opening through a wall between spaces ``a`` and ``b``: cell rectangle rows y0:y1, cols x0:x1."""

    a: int
    b: int
    x0: int
    y0: int
    x1: int
    y1: int


class _Plan:
    """Spaces and doors of one layout in cell units, plus the cell sizes every step uses."""

    def __init__(self, cfg: FloorPlanConfig, frame_hw: tuple[int, int], rng: np.random.Generator) -> None:
        res = cfg.resolution_m
        self.rng = rng
        self.res = res
        self.h, self.w = frame_hw
        self.wall = max(1, round(cfg.wall_thickness_m / res))
        self.ext_wall = max(1, round(cfg.exterior_wall_thickness_m / res))
        self.door = math.ceil(cfg.door_width_m / res - 1e-9)
        self.jamb = max(1, round(DOOR_JAMB_M / res))
        self.corridor = max(1, round(cfg.corridor_width_m / res))
        self.room_min = max(1, round(cfg.min_room_size_m / res))
        self.room_max = max(self.room_min, round(cfg.max_room_size_m / res))
        self.wide_opening = max(self.door, round(_WIDE_OPENING_MAX_M / res))
        border = round(cfg.outside_margin_m / res) + self.ext_wall
        self.box = (border, border, self.w - border, self.h - border)  # interior x0, y0, x1, y1
        self.spaces: list[_Space] = []
        self.doors: list[_Door] = []

    def add_space(self, x0: int, y0: int, x1: int, y1: int, kind: str) -> int:
        self.spaces.append(_Space(x0, y0, x1, y1, kind))
        return len(self.spaces) - 1

    def carve(self, s: _Space) -> tuple[int, int, int, int]:
        """Free interior of a space: its tile minus half a wall on every side inside the building."""
        bx0, by0, bx1, by1 = self.box
        lead, trail = self.wall - self.wall // 2, self.wall // 2
        return (s.x0 if s.x0 == bx0 else s.x0 + lead, s.y0 if s.y0 == by0 else s.y0 + lead,
                s.x1 if s.x1 == bx1 else s.x1 - trail, s.y1 if s.y1 == by1 else s.y1 - trail)

    def wall_span(self, boundary: int) -> tuple[int, int]:
        """Cells [start, stop) of the wall centred on a tile boundary."""
        start = boundary - self.wall // 2
        return start, start + self.wall

    def door_span(self, lo: int, hi: int, width: int) -> tuple[int, int]:
        """A random [start, stop) of ``width`` cells inside [lo, hi), jambs kept where there is room."""
        room = hi - lo
        if room <= width:
            return lo, hi
        jamb = min(self.jamb, (room - width) // 2)
        start = int(self.rng.integers(lo + jamb, hi - jamb - width + 1))
        return start, start + width

    def add_door(self, a: int, b: int, axis: str, boundary: int, lo: int, hi: int) -> None:
        """Door across the boundary between spaces a and b; ``axis`` "x": the boundary is a column."""
        w0, w1 = self.wall_span(boundary)
        if axis == "x":
            self.doors.append(_Door(a, b, w0, lo, w1, hi))
        else:
            self.doors.append(_Door(a, b, lo, w0, hi, w1))

    def connected_without(self, removed: set[int]) -> bool:
        """Whether the non-void spaces outside ``removed`` are linked by doors into one group."""
        alive = {i for i, s in enumerate(self.spaces) if s.kind != "void" and i not in removed}
        if not alive:
            return False
        links: dict[int, list[int]] = {i: [] for i in alive}
        for d in self.doors:
            if d.a in alive and d.b in alive:
                links[d.a].append(d.b)
                links[d.b].append(d.a)
        start = next(iter(alive))
        seen, todo = {start}, [start]
        while todo:
            for j in links[todo.pop()]:
                if j not in seen:
                    seen.add(j)
                    todo.append(j)
        return seen == alive


def _split_lengths(rng: np.random.Generator, length: int, min_len: int, max_len: int) -> np.ndarray:
    """Random part lengths (cells) summing to ``length``, each >= min_len, mostly <= max_len (one part if too short)."""
    n_high = length // min_len
    if n_high <= 1:
        return np.array([length])
    n = int(rng.integers(min(max(1, math.ceil(length / max_len)), n_high), n_high + 1))
    share = rng.dirichlet(np.full(n, 2.0)) * (length - n * min_len)
    edges = np.round(np.concatenate(([0.0], np.cumsum(min_len + share)))).astype(np.int64)
    edges[-1] = length
    return np.diff(edges)


# ---------------------------------------------------------------------- corridor layout
_Pieces = list[tuple[int, int, int]]  # a corridor band's spaces from left to right: (x0, x1, space index)


def _layout_corridors(plan: _Plan) -> bool:
    """Double-loaded corridors with rooms off them; False when the building is too small for one."""
    bands = _stack_bands(plan)
    if bands is None:
        return False
    y_edges = [plan.box[1]]
    for _, height in bands:
        y_edges.append(y_edges[-1] + height)
    corridor_bands = [i for i, (kind, _) in enumerate(bands) if kind == "corridor"]
    caps, cross_x = _corridor_ends_and_crossings(plan, corridor_bands)
    band_pieces = _add_corridors(plan, corridor_bands, y_edges, caps, cross_x)
    _add_room_rows(plan, bands, y_edges, band_pieces, cross_x)
    return True


def _stack_bands(plan: _Plan) -> list[tuple[str, int]] | None:
    """Top-to-bottom bands ("row" | "corridor", height in cells) filling the interior height:
    k units of [room row, corridor, room row], or one single-loaded corridor; None when nothing fits."""
    rng = plan.rng
    span_y = plan.box[3] - plan.box[1]
    corr_tile = plan.corridor + plan.wall
    rmin, rmax = plan.room_min, plan.room_max
    depths = {k: (span_y - k * corr_tile) / (2 * k) for k in range(1, max(2, span_y // corr_tile))}
    valid = [k for k, d in depths.items() if rmin <= d <= rmax]
    if not valid:  # the shallowest rows deeper than allowed, or k = 0: single-loaded
        valid = [min((k for k, d in depths.items() if d >= rmin), key=lambda k: depths[k], default=0)]
    weights = np.array([1.0 / max(k, 1) ** 2 for k in valid])  # prefer few corridors and deep rooms
    k = int(valid[int(rng.choice(len(valid), p=weights / weights.sum()))])
    if k == 0:
        if span_y - corr_tile < rmin:
            return None
        bands = [("row", span_y - corr_tile), ("corridor", corr_tile)]
        return bands[::-1] if rng.random() < 0.5 else bands
    bands = []
    for _ in range(k):
        d = depths[k]
        skew_max = max(0.0, min(0.15, (d - rmin) / d))
        skew = rng.uniform(-skew_max, skew_max)
        bands += [("row", max(rmin, round(d * (1 + skew)))), ("corridor", corr_tile), ("row", max(rmin, round(d * (1 - skew))))]
    bands[-1] = ("row", bands[-1][1] + span_y - sum(h for _, h in bands))  # absorb rounding
    return bands


def _corridor_ends_and_crossings(plan: _Plan, corridor_bands: list[int]) -> tuple[dict[int, tuple[int, int]], list[tuple[int, int]]]:
    """Per corridor band, the widths of the rooms capping its left and right ends (0: none), and the
    column spans of the cross corridors joining neighbouring corridors (at the ends or inside)."""
    rng = plan.rng
    bx0, _, bx1, _ = plan.box
    span_x = bx1 - bx0
    corr_tile = plan.corridor + plan.wall
    rmin, rmax = plan.room_min, plan.room_max
    several = len(corridor_bands) > 1
    cross_at_end = {side: several and rng.random() < 0.4 for side in ("left", "right")}
    caps: dict[int, tuple[int, int]] = {}
    for ci in corridor_bands:
        left = int(rng.integers(rmin, rmax + 1)) if not cross_at_end["left"] and rng.random() < _END_ROOM_PROBABILITY else 0
        right = int(rng.integers(rmin, rmax + 1)) if not cross_at_end["right"] and rng.random() < _END_ROOM_PROBABILITY else 0
        caps[ci] = (left, right) if span_x - left - right >= 2 * rmin else (0, 0)
    cross_x: list[tuple[int, int]] = []
    if cross_at_end["left"]:
        cross_x.append((bx0, bx0 + corr_tile))
    if cross_at_end["right"]:
        cross_x.append((bx1 - corr_tile, bx1))
    if several:
        # Inner crossings: evenly spread slots, each leaving at least one room between crossings and caps.
        lo = bx0 + max(max(c[0] for c in caps.values()), corr_tile if cross_at_end["left"] else 0) + rmin
        hi = bx1 - max(max(c[1] for c in caps.values()), corr_tile if cross_at_end["right"] else 0) - rmin - corr_tile
        most = max(1, min(3, round(span_x * plan.res / _CROSS_CORRIDOR_SPACING_M)))
        wanted = int(rng.integers(0 if cross_x else 1, most + 1))
        if hi >= lo and wanted:
            slot = (hi - lo) / wanted
            for i in range(wanted):
                a = lo + i * slot
                b = a + slot - (corr_tile + rmin if i < wanted - 1 else 0)
                if b >= a:
                    x = int(rng.integers(int(a), int(b) + 1))
                    cross_x.append((x, x + corr_tile))
        if not cross_x:  # too short for an inner crossing: join the corridors at the left end
            cross_x.append((bx0, bx0 + corr_tile))
            caps = {ci: (0, right) for ci, (_, right) in caps.items()}
    return caps, sorted(cross_x)


def _add_corridors(plan: _Plan, corridor_bands: list[int], y_edges: list[int], caps: dict[int, tuple[int, int]],
                   cross_x: list[tuple[int, int]]) -> dict[int, _Pieces]:
    """Corridor spaces, their end rooms, and the cross-corridor pieces (open to both corridors)."""
    bx0, _, bx1, _ = plan.box
    band_pieces: dict[int, _Pieces] = {}
    for ci in corridor_bands:
        y0, y1 = y_edges[ci], y_edges[ci + 1]
        left, right = caps[ci]
        corr = plan.add_space(bx0 + left, y0, bx1 - right, y1, "corridor")
        _, cy0, _, cy1 = plan.carve(plan.spaces[corr])
        pieces = [(bx0 + left, bx1 - right, corr)]
        if left:
            cap = plan.add_space(bx0, y0, bx0 + left, y1, "room")
            plan.add_door(cap, corr, "x", bx0 + left, *plan.door_span(cy0, cy1, plan.door))
            pieces.insert(0, (bx0, bx0 + left, cap))
        if right:
            cap = plan.add_space(bx1 - right, y0, bx1, y1, "room")
            plan.add_door(corr, cap, "x", bx1 - right, *plan.door_span(cy0, cy1, plan.door))
            pieces.append((bx1 - right, bx1, cap))
        band_pieces[ci] = pieces
    for upper, lower in zip(corridor_bands, corridor_bands[1:]):
        y0, y1 = y_edges[upper + 1], y_edges[lower]
        for x0, x1 in cross_x:
            piece = plan.add_space(x0, y0, x1, y1, "corridor")
            cx0, _, cx1, _ = plan.carve(plan.spaces[piece])
            plan.add_door(_piece_at(band_pieces[upper], x0, x1), piece, "y", y0, cx0, cx1)
            plan.add_door(piece, _piece_at(band_pieces[lower], x0, x1), "y", y1, cx0, cx1)
    return band_pieces


def _add_room_rows(plan: _Plan, bands: list[tuple[str, int]], y_edges: list[int], band_pieces: dict[int, _Pieces],
                   cross_x: list[tuple[int, int]]) -> None:
    """Rooms in every row band, split at cross corridors and at the end rooms of the corridors they face.

    Back-to-back rows between two corridors are filled together: some stretches become halls
    as deep as both rows, with doors to both corridors.
    """
    rng = plan.rng
    rmin, rmax = plan.room_min, plan.room_max
    bx0, _, bx1, _ = plan.box

    def cuts_of(band: int) -> set[int]:
        return {x for x0, x1, _ in band_pieces[band] for x in (x0, x1)} | {bx0, bx1}

    bi = 0
    while bi < len(bands):
        if bands[bi][0] != "row":
            bi += 1
            continue
        y0, y1 = y_edges[bi], y_edges[bi + 1]
        if bi + 1 < len(bands) and bands[bi + 1][0] == "row":  # back-to-back pair between corridors
            y2 = y_edges[bi + 2]
            above, below = (y0, band_pieces[bi - 1]), (y2, band_pieces[bi + 2])
            for seg in _segments(cuts_of(bi - 1) | cuts_of(bi + 2), cross_x):
                if seg[1] - seg[0] >= 2 * rmin and rng.random() < _HALL_PROBABILITY:
                    _fill_rooms(plan, seg, y0, y2, above, below, 2 * rmin, 3 * rmax)
                else:
                    _fill_rooms(plan, seg, y0, y1, above, None, rmin, rmax)
                    _fill_rooms(plan, seg, y1, y2, None, below, rmin, rmax)
            bi += 2
            continue
        faces_above = bi > 0 and bands[bi - 1][0] == "corridor"
        faced = bi - 1 if faces_above else bi + 1
        side = (y0 if faces_above else y1, band_pieces[faced])
        for seg in _segments(cuts_of(faced), []):
            widest = rmax * (2 if rng.random() < _LARGE_ROOM_PROBABILITY else 1)
            _fill_rooms(plan, seg, y0, y1, side if faces_above else None, None if faces_above else side, rmin, widest)
        bi += 1


def _fill_rooms(plan: _Plan, segment: tuple[int, int], y0: int, y1: int,
                above: tuple[int, list[tuple[int, int, int]]] | None,
                below: tuple[int, list[tuple[int, int, int]]] | None, min_len: int, max_len: int) -> None:
    """Rooms side by side along ``segment`` (columns) spanning rows y0:y1, each with a door to the
    corridor band above and/or below (given as (boundary row, pieces)); some neighbours share a door."""
    rng = plan.rng
    x, previous = segment[0], None
    for width in _split_lengths(rng, segment[1] - segment[0], min_len, max_len):
        room = plan.add_space(x, y0, x + int(width), y1, "room")
        cx0, cy0, cx1, cy1 = plan.carve(plan.spaces[room])
        for side, is_above in ((above, True), (below, False)):
            if side is None:
                continue
            boundary, pieces = side
            target = _piece_at(pieces, x, x + int(width))
            a, b = (target, room) if is_above else (room, target)
            plan.add_door(a, b, "y", boundary, *plan.door_span(cx0, cx1, plan.door))
        if previous is not None and rng.random() < _CONNECTING_DOOR_PROBABILITY:
            plan.add_door(previous, room, "x", x, *plan.door_span(cy0, cy1, plan.door))
        previous = room
        x += int(width)


def _piece_at(pieces: _Pieces, x0: int, x1: int) -> int:
    """The space of a corridor band (corridor or end room) that holds the middle of columns [x0, x1)."""
    mid = (x0 + x1) // 2
    for p0, p1, space in pieces:
        if p0 <= mid < p1:
            return space
    return pieces[-1][2]


def _segments(cuts: set[int], blocked: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Column ranges between consecutive cut points, leaving out the blocked ranges (cross corridors)."""
    points = sorted(cuts | {x for span in blocked for x in span})
    return [(a, b) for a, b in zip(points, points[1:])
            if b > a and not any(x0 <= a and b <= x1 for x0, x1 in blocked)]


# ---------------------------------------------------------------------- room (BSP) layout
def _layout_rooms(plan: _Plan) -> None:
    """Binary space partition into rooms, one door (or wide opening) across every split wall."""
    rng = plan.rng
    rmin, rmax = plan.room_min, plan.room_max
    # Each pending node: tile rect and the door openings on its boundary [(axis, boundary, lo, hi)]:
    # axis "x": the door crosses the vertical wall on column boundary ``boundary`` and spans rows lo:hi;
    # axis "y": it crosses a horizontal wall and spans columns lo:hi.
    stack: list[tuple[int, int, int, int, list[tuple[str, int, int, int]]]] = [(*plan.box, [])]
    building_area = (plan.box[2] - plan.box[0]) * (plan.box[3] - plan.box[1])
    while stack:
        x0, y0, x1, y1, doors = stack.pop()
        w, h = x1 - x0, y1 - y0
        options = []
        if w > rmax or h > rmax:
            options = ["x", "y"] if w >= h else ["y", "x"]
        small_enough = max(w, h) <= 1.5 * rmax and w * h <= 0.4 * building_area
        if options and small_enough and rng.random() < _LARGE_ROOM_PROBABILITY:
            options = []  # a living room: left larger than max_room_size_m
        elif not options and max(w, h) >= 2 * rmin and rng.random() < 0.15:
            options = ["x" if w >= h else "y"]
        split = None
        for axis in options:
            lo, hi = (x0, x1) if axis == "x" else (y0, y1)
            candidates = np.arange(lo + rmin, hi - rmin + 1)
            if candidates.size == 0:
                continue
            ok = np.ones(candidates.size, dtype=bool)
            w0 = candidates - plan.wall // 2
            for door_axis, _, d0, d1 in doors:  # the new wall must miss the doors in the walls it meets
                if door_axis != axis:
                    ok &= (w0 + plan.wall <= d0 - plan.jamb) | (w0 >= d1 + plan.jamb)
            if ok.any():
                split = (axis, int(candidates[ok][rng.integers(int(ok.sum()))]))
                break
        if split is None:
            plan.add_space(x0, y0, x1, y1, "room")
            continue
        axis, s = split
        node = plan.carve(_Space(x0, y0, x1, y1, "room"))
        lo, hi = (node[1], node[3]) if axis == "x" else (node[0], node[2])
        width = plan.door
        if rng.random() < _WIDE_OPENING_PROBABILITY and hi - lo - 2 * plan.jamb > plan.door:
            width = int(rng.integers(plan.door, min(plan.wide_opening, hi - lo - 2 * plan.jamb) + 1))
        d0, d1 = plan.door_span(lo, hi, width)
        plan.add_door(-1, -1, axis, s, d0, d1)
        w0 = plan.wall_span(s)[0]
        low_edge = x0 if axis == "x" else y0
        first, second = [(axis, s, d0, d1)], [(axis, s, d0, d1)]
        for door in doors:  # hand each boundary door to the child whose boundary holds it
            if door[0] == axis:  # on a wall parallel to the split: the low or the high side
                (first if door[1] == low_edge else second).append(door)
            else:  # on a wall the split crosses: which side of the new wall
                (first if door[3] <= w0 else second).append(door)
        if axis == "x":
            stack += [(x0, y0, s, y1, first), (s, y0, x1, y1, second)]
        else:
            stack += [(x0, y0, x1, s, first), (x0, s, x1, y1, second)]
    _link_doors(plan)


def _link_doors(plan: _Plan) -> None:
    """Fill in which two rooms each BSP door joins (the rooms whose interiors touch its ends)."""
    carves = [plan.carve(s) for s in plan.spaces]
    for door in plan.doors:
        touching = [i for i, (cx0, cy0, cx1, cy1) in enumerate(carves)
                    if cx0 <= door.x1 and door.x0 <= cx1 and cy0 <= door.y1 and door.y0 <= cy1
                    and (cx0 < door.x1 and door.x0 < cx1 or cy0 < door.y1 and door.y0 < cy1)]
        if len(touching) != 2:
            raise RuntimeError(f"floor-plan generator bug: door {door} touches spaces {touching}, not two")
        door.a, door.b = touching


# ---------------------------------------------------------------------- outline, clutter, raster
def _cut_notches(plan: _Plan, probability: float) -> None:
    """Leave some corner rooms out of the building when the rest stays connected."""
    if probability <= 0:
        return
    bx0, by0, bx1, by1 = plan.box
    removed: set[int] = set()
    for corner_x, corner_y in ((bx0, by0), (bx1, by0), (bx0, by1), (bx1, by1)):
        draw = plan.rng.random()
        if len(removed) >= _MAX_NOTCHES or draw >= probability:
            continue
        for i, s in enumerate(plan.spaces):
            if s.kind == "room" and corner_x in (s.x0, s.x1) and corner_y in (s.y0, s.y1):
                rooms_left = sum(1 for t in plan.spaces if t.kind == "room") - len(removed) - 1
                if rooms_left >= 3 and plan.connected_without(removed | {i}):
                    removed.add(i)
                break
    for i in removed:
        plan.spaces[i].kind = "void"
    plan.doors = [d for d in plan.doors if d.a not in removed and d.b not in removed]


def _place_clutter(plan: _Plan, density: float, res: float) -> list[tuple[int, int, int, int]]:
    """Furniture boxes (x0, y0, x1, y1) in rooms, each flush to walls or >= one door width from them.

    Boxes keep a door width from each other and from every door, so the free space of a
    room stays one piece that a robot of door width can cross (boxes are bites out of
    the room's boundary or islands inside it, never bridges).
    """
    if density <= 0:
        return []
    rng = plan.rng
    gap = plan.door
    size_lo = max(plan.wall, round(_CLUTTER_SIZE_RANGE_M[0] / res), 1)
    size_hi = max(size_lo, round(_CLUTTER_SIZE_RANGE_M[1] / res))
    doors_of: dict[int, list[_Door]] = {}
    for d in plan.doors:
        doors_of.setdefault(d.a, []).append(d)
        doors_of.setdefault(d.b, []).append(d)
    boxes: list[tuple[int, int, int, int]] = []
    for i, space in enumerate(plan.spaces):
        if space.kind != "room":
            continue
        cx0, cy0, cx1, cy1 = plan.carve(space)
        rw, rh = cx1 - cx0, cy1 - cy0
        limit_w, limit_h = min(size_hi, rw - gap - 1), min(size_hi, rh - gap - 1)
        if limit_w < size_lo or limit_h < size_lo:
            continue
        keep_out = [(d.x0 - gap, d.y0 - gap, d.x1 + gap, d.y1 + gap) for d in doors_of.get(i, [])]
        target = density * rw * rh
        covered = 0
        placed: list[tuple[int, int, int, int]] = []
        draws = rng.random((12, 6))
        for u in draws:
            if covered >= target:
                break
            bw = size_lo + int(u[0] * (limit_w - size_lo + 1))
            bh = size_lo + int(u[1] * (limit_h - size_lo + 1))
            x = _box_offset(cx0, rw, bw, gap, u[2], u[4] < 0.7)
            y = _box_offset(cy0, rh, bh, gap, u[3], u[5] < 0.7)
            if x is None or y is None:
                continue
            box = (x, y, x + bw, y + bh)
            if any(_overlaps(box, k) for k in keep_out):
                continue
            if any(_overlaps(box, (p[0] - gap, p[1] - gap, p[2] + gap, p[3] + gap)) for p in placed):
                continue
            placed.append(box)
            covered += bw * bh
        boxes += placed
    return boxes


def _box_offset(start: int, length: int, size: int, gap: int, u: float, flush: bool) -> int | None:
    """Box start along one axis of a room: flush to one end, or at least ``gap`` from both ends."""
    if flush:
        return start if u < 0.5 else start + length - size
    free = length - size - 2 * gap
    if free < 0:
        return None
    return start + gap + int(u * (free + 1))


def _overlaps(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _rasterise(plan: _Plan, boxes: list[tuple[int, int, int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Cells of the plan (walls = what is left between carved interiors) and the corridor mask."""
    cells = np.full((plan.h, plan.w), UNKNOWN, dtype=np.uint8)
    corridors = np.zeros((plan.h, plan.w), dtype=bool)
    e = plan.ext_wall
    carves = [(plan.carve(s), s.kind) for s in plan.spaces if s.kind != "void"]
    for (x0, y0, x1, y1), _ in carves:
        cells[y0 - e:y1 + e, x0 - e:x1 + e] = OCCUPIED
    for (x0, y0, x1, y1), kind in carves:
        cells[y0:y1, x0:x1] = FREE
        if kind == "corridor":
            corridors[y0:y1, x0:x1] = True
    for d in plan.doors:
        cells[d.y0:d.y1, d.x0:d.x1] = FREE
    for x0, y0, x1, y1 in boxes:
        cells[y0:y1, x0:x1] = OCCUPIED
    return cells, corridors


# ---------------------------------------------------------------------- public entry point
def generate_floor_plan(seed: int, config: FloorPlanConfig | str = "office") -> OccupancyGrid:
    """A procedural floor plan: same seed and config give the identical map.

    Cells are FREE inside the building, OCCUPIED on walls and furniture, UNKNOWN outside
    the exterior wall; ``coverage`` is the building's free space (one 4-connected region)
    and ``start_poses`` holds one pose of maximal clearance (in a corridor when there is one).
    """
    if isinstance(config, str):
        if config not in FLOOR_PLAN_PRESETS:
            raise ConfigError(f"unknown floor-plan preset {config!r}; choose one of {sorted(FLOOR_PLAN_PRESETS)}")
        config = FLOOR_PLAN_PRESETS[config]
    elif not isinstance(config, FloorPlanConfig):
        raise ConfigError(f"config must be a FloorPlanConfig or a preset name, got {type(config).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    res = config.resolution_m
    height, width = round(config.height_m / res), round(config.width_m / res)

    layout = config.layout
    if layout == "mixed":
        layout = "corridors" if rng.random() < 0.5 else "rooms"
    transposed = layout == "corridors" and height > width  # corridors run along the long side
    frame = (width, height) if transposed else (height, width)
    plan = _Plan(config, frame, rng)
    if layout != "corridors" or not _layout_corridors(plan):
        plan = _Plan(config, frame, rng)
        _layout_rooms(plan)
    _cut_notches(plan, config.notch_probability)
    cells, corridors = _rasterise(plan, _place_clutter(plan, config.clutter_density, res))
    if transposed:
        cells, corridors = np.ascontiguousarray(cells.T), np.ascontiguousarray(corridors.T)

    free = cells == FREE
    clearance = clearance_cells_map(cells)
    preferred = np.where(corridors, clearance, 0.0) if corridors.any() else clearance
    if preferred.max() * res < 0.5 <= clearance.max() * res:
        preferred = clearance
    row, col = np.unravel_index(int(np.argmax(preferred)), preferred.shape)
    start = Pose((col + 0.5) * res, (cells.shape[0] - row - 0.5) * res, 0.0)
    return OccupancyGrid(cells=cells, resolution_m=res, origin_m=(0.0, 0.0), name=f"{config.name}-{int(seed)}",
                         source="procedural", coverage=free, start_poses=(start,))
