"""Numba kernels: exact 4-connected grid ray traversal (Amanatides & Woo 1987) and the belief update along it.

One traversal routine, :func:`_trace_beam`, serves three kernels so that the sensor and
the belief map always walk exactly the same cells:

* :func:`cast_beams` - the lidar alone: where each beam stops on a blocking mask;
* :func:`cast_and_mark_beams` - the lidar and the belief update fused in one pass (fast path);
* :func:`mark_beams` - the belief update from an existing scan (no ground truth needed: it
  walks each beam again and stops at the scan's recorded end cell).

Geometry, in the continuous cell coordinates of :mod:`senseexpo_gym.core.grid` (row 0 at the
top, cell ``(r, c)`` spans ``[r, r + 1) x [c, c + 1)``): a beam at world angle ``a`` moves by
``(d_row, d_col) = (-sin a, cos a)`` cells per cell of travel. The traversal visits every
cell the ray crosses with positive length, in order, moving to a 4-neighbour at each step,
so it can never slip between two diagonally touching blocking cells.

Exact corner crossings (the ray meets a cell corner: both boundaries at the same distance,
in floating point): the move is *blocked if either side cell blocks*. The side cell across
the column boundary is tested first, then the one across the row boundary; the first that
blocks is the hit cell. When neither blocks, the ray continues into the diagonal cell and
the two side cells, touched at a single point only, are not visited.

A beam's range is the distance (in cells) from the start to the boundary of the first
blocking cell; a beam that reaches ``max_t`` without entering a blocking cell has no hit (a
cell entered exactly at ``max_t`` still counts as reached). A start cell that blocks (or
lies off the map) is a hit at range 0.

Belief update rule (codes FREE=0 / UNKNOWN=1 / OCCUPIED=2): every visited cell before the hit
is observed FREE, the hit cell (when on the map) OCCUPIED; only UNKNOWN cells change, so an
observation is never overwritten. The traversal appends each newly observed cell to a buffer;
a second loop in the same kernel call makes those cells certain in the predicted map (0.0
free, 1.0 occupied) and counts them. Keeping the bookkeeping out of the traversal loop, and
indexing with unsigned flat indices, keeps the loop free of calls and reference counting.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_UNKNOWN = 1
_FREE = 0
_OCCUPIED = 2

# Layout of the int64 statistics vector the marking kernels fill (see new_stats()).
STAT_NEW_OBSERVED = 0
STAT_NEW_FREE = 1
STAT_NEW_OCCUPIED = 2
STAT_NEW_COVERAGE = 3
STAT_PRED_FREE_COVERAGE_DELTA = 4
STAT_ROW_MIN = 5
STAT_ROW_MAX = 6
STAT_COL_MIN = 7
STAT_COL_MAX = 8
NUM_STATS = 9

_BIG = np.iinfo(np.int64).max
#: Target cell of a replayed beam that hit nothing (no cell has this coordinate).
NO_TARGET = -(1 << 40)


def new_stats() -> np.ndarray:
    """A fresh statistics vector: zero counts and an empty bounding box of changed cells."""
    stats = np.zeros(NUM_STATS, dtype=np.int64)
    stats[STAT_ROW_MIN] = _BIG
    stats[STAT_COL_MIN] = _BIG
    stats[STAT_ROW_MAX] = -1
    stats[STAT_COL_MAX] = -1
    return stats


def padded_blocking_mask(cells: np.ndarray) -> np.ndarray:
    """(H + 2, W + 2) uint8 mask, 1 where a cell blocks beams: every non-FREE cell and a one-cell border off the map."""
    h, w = cells.shape
    blocking = np.ones((h + 2, w + 2), dtype=np.uint8)
    blocking[1:-1, 1:-1] = cells != _FREE
    return blocking


@numba.njit(cache=True, nogil=True, inline="always")
def _is_replay_end(height, width, r, c, target_r, target_c):
    """Replay mode: the beam ends at its recorded end cell, or where it leaves the map (scalars only)."""
    return r < 0 or r >= height or c < 0 or c >= width or (r == target_r and c == target_c)


@numba.njit(cache=True, nogil=True, inline="always")
def _axis_start(position, cell, direction):
    """Amanatides-Woo set-up along one axis: (cell step, ray parameter t of the first cell boundary, t per cell)."""
    if direction > 0.0:
        return 1, (cell + 1 - position) / direction, 1.0 / direction
    if direction < 0.0:
        return -1, (position - cell) / -direction, -1.0 / direction
    return 0, math.inf, math.inf


@numba.njit(cache=True, nogil=True, inline="always")
def _trace_beam(blocking, height, width, row0, col0, d_row, d_col, max_t, target_r, target_c,
                observed, new_cells, n_new):
    """Walk one beam of unit direction (d_row, d_col); returns (range_cells, hit, end_row, end_col, n_new).

    Sensor mode: ``blocking`` is the flattened padded mask. Replay mode: ``blocking`` is None and
    the beam stops at cell (target_r, target_c) (NO_TARGET for a beam without a hit) or off the map.
    Unless ``observed`` (the flattened observed map) is None, every visited cell still UNKNOWN gets
    its first observation and ``(flat index, row, col)`` is appended to ``new_cells``.

    The ``is None`` tests are resolved at compile time. The stop test and the marking are written
    out in place (no helper calls taking arrays): numba would add reference counting to every
    step and make the loop several times slower.
    """
    r = int(math.floor(row0))
    c = int(math.floor(col0))
    if r < 0 or r >= height or c < 0 or c >= width:
        return 0.0, True, r, c, n_new  # the sensor sits off the map: blocked at once
    padded_width = width + 2
    step_c, t_next_c, t_delta_c = _axis_start(col0, c, d_col)
    step_r, t_next_r, t_delta_r = _axis_start(row0, r, d_row)
    p = (r + 1) * padded_width + c + 1  # flat index in the padded blocking mask
    o = r * width + c  # flat index in the belief maps
    p_step_r = step_r * padded_width
    o_step_r = step_r * width

    t = 0.0
    hit = False
    while True:
        # -- does the beam stop in the current cell (r, c)?
        if blocking is not None:
            stop = blocking[np.uintp(p)] != 0  # padded mask: the off-map border blocks
        else:
            stop = _is_replay_end(height, width, r, c, target_r, target_c)
        if stop:
            hit = True
            break
        # -- visit it
        if observed is not None:
            if observed[np.uintp(o)] == _UNKNOWN:
                observed[np.uintp(o)] = _FREE
                new_cells[n_new, 0] = o
                new_cells[n_new, 1] = r
                new_cells[n_new, 2] = c
                n_new += 1
        # -- step to the next cell
        if t_next_c < t_next_r:
            t = t_next_c
            if t > max_t:
                break
            c += step_c
            p += step_c
            o += step_c
            t_next_c += t_delta_c
        elif t_next_r < t_next_c:
            t = t_next_r
            if t > max_t:
                break
            r += step_r
            p += p_step_r
            o += o_step_r
            t_next_r += t_delta_r
        else:  # exact corner crossing: blocked if either side cell blocks (column side tested first)
            t = t_next_c
            if t > max_t:
                break
            if blocking is not None:
                stop = blocking[np.uintp(p + step_c)] != 0
            else:
                stop = _is_replay_end(height, width, r, c + step_c, target_r, target_c)
            if stop:
                c += step_c
                o += step_c
                hit = True
                break
            if blocking is not None:
                stop = blocking[np.uintp(p + p_step_r)] != 0
            else:
                stop = _is_replay_end(height, width, r + step_r, c, target_r, target_c)
            if stop:
                r += step_r
                o += o_step_r
                hit = True
                break
            r += step_r
            c += step_c
            p += p_step_r + step_c
            o += o_step_r + step_c
            t_next_c += t_delta_c
            t_next_r += t_delta_r
    if not hit:
        return max_t, False, r, c, n_new
    if observed is not None:
        if 0 <= r < height and 0 <= c < width and observed[o] == _UNKNOWN:
            observed[o] = _OCCUPIED
            new_cells[n_new, 0] = o
            new_cells[n_new, 1] = r
            new_cells[n_new, 2] = c
            n_new += 1
    return t, True, r, c, n_new


def new_cells_rows(height: int, width: int, num_beams: int, max_t: float) -> int:
    """Rows a new-cells buffer needs for one scan: each cell at most once, each beam at most
    ``max_t * (|d_row| + |d_col|) + 2`` crossings (<= 1.5 max_t + 2) plus its start and hit cells."""
    per_beam = int(1.5 * min(max_t, 4.0 * (height + width))) + 4
    return max(1, min(height * width, num_beams * per_beam))


def new_cells_buffer(rows: int) -> np.ndarray:
    """A (rows, 3) int64 buffer the marking kernels fill with ``(flat index, row, col)`` of each newly observed cell."""
    return np.empty((rows, 3), dtype=np.int64)


@numba.njit(cache=True, nogil=True)
def _account_new_cells(observed, predicted, coverage, free_threshold, new_cells, n_new, stats):
    """Make the newly observed cells (rows ``(flat index, row, col)``) certain in ``predicted``
    (0 free, 1 occupied) and add them to ``stats``; all maps flattened."""
    new_free = 0
    new_coverage = 0
    pred_free_delta = 0
    row_min, row_max = stats[STAT_ROW_MIN], stats[STAT_ROW_MAX]
    col_min, col_max = stats[STAT_COL_MIN], stats[STAT_COL_MAX]
    for k in range(n_new):
        o = new_cells[k, 0]
        r = new_cells[k, 1]
        c = new_cells[k, 2]
        probability = 0.0 if observed[o] == _FREE else 1.0
        new_free += observed[o] == _FREE
        previous = predicted[o]
        predicted[o] = probability
        if coverage[o]:
            new_coverage += 1
            pred_free_delta += int(probability < free_threshold) - int(previous < free_threshold)
        row_min = min(row_min, r)
        row_max = max(row_max, r)
        col_min = min(col_min, c)
        col_max = max(col_max, c)
    stats[STAT_NEW_OBSERVED] += n_new
    stats[STAT_NEW_FREE] += new_free
    stats[STAT_NEW_OCCUPIED] += n_new - new_free
    stats[STAT_NEW_COVERAGE] += new_coverage
    stats[STAT_PRED_FREE_COVERAGE_DELTA] += pred_free_delta
    stats[STAT_ROW_MIN], stats[STAT_ROW_MAX] = row_min, row_max
    stats[STAT_COL_MIN], stats[STAT_COL_MAX] = col_min, col_max


@numba.njit(cache=True, nogil=True)
def _beam_geometry(heading, offsets, offset_cos, offset_sin, out_angles, out_directions):
    """World angles (wrapped to [-pi, pi)) and unit directions (d_row, d_col) of all beams, by rotating the offsets."""
    cos_h = math.cos(heading)
    sin_h = math.sin(heading)
    for i in range(offsets.shape[0]):
        angle = heading + offsets[i]
        out_angles[i] = angle - 2.0 * math.pi * math.floor((angle + math.pi) / (2.0 * math.pi))
        out_directions[i, 0] = -(sin_h * offset_cos[i] + cos_h * offset_sin[i])  # -sin(heading + offset)
        out_directions[i, 1] = cos_h * offset_cos[i] - sin_h * offset_sin[i]  # cos(heading + offset)


@numba.njit(cache=True, nogil=True)
def _cast(blocking, row0, col0, heading, offsets, offset_cos, offset_sin, max_t, resolution_m, max_range_m, skip,
          observed, predicted, coverage, free_threshold, stats, new_cells,
          out_angles, out_directions, out_ranges_m, out_hits, out_end_rc):
    """Cast every beam on the padded ``blocking`` mask and, unless ``observed`` is None, mark the beams
    not ``skip``-ped on the belief maps. Outputs per beam: world angle, direction, range in metres
    (``max_range_m`` without a hit or when skipped), hit flag (False when skipped), end cell. ``new_cells``
    (:func:`new_cells_buffer` of :func:`new_cells_rows` rows) receives the newly observed cells."""
    height = blocking.shape[0] - 2
    width = blocking.shape[1] - 2
    flat_blocking = blocking.reshape(blocking.size)
    flat_observed = None if observed is None else observed.reshape(observed.size)
    n_new = 0
    _beam_geometry(heading, offsets, offset_cos, offset_sin, out_angles, out_directions)
    for i in range(offsets.shape[0]):
        d_row = out_directions[i, 0]
        d_col = out_directions[i, 1]
        if flat_observed is not None and not skip[i]:
            t, hit, r, c, n_new = _trace_beam(flat_blocking, height, width, row0, col0, d_row, d_col, max_t,
                                              NO_TARGET, NO_TARGET, flat_observed, new_cells, n_new)
        else:
            t, hit, r, c, _ = _trace_beam(flat_blocking, height, width, row0, col0, d_row, d_col, max_t,
                                          NO_TARGET, NO_TARGET, None, new_cells, 0)
        hit = hit and not skip[i]
        out_hits[i] = hit
        out_ranges_m[i] = min(t * resolution_m, max_range_m) if hit else max_range_m
        out_end_rc[i, 0] = r
        out_end_rc[i, 1] = c
    if observed is not None:
        _account_new_cells(flat_observed, predicted.reshape(predicted.size), coverage.reshape(coverage.size),
                           free_threshold, new_cells, n_new, stats)


@numba.njit(cache=True, nogil=True)
def cast_beams(blocking, row0, col0, heading, offsets, offset_cos, offset_sin, max_t, resolution_m, max_range_m,
               skip, out_angles, out_directions, out_ranges_m, out_hits, out_end_rc):
    """Sensor only: angle, direction, range, hit flag and end cell of each beam (see :func:`_cast`)."""
    _cast(blocking, row0, col0, heading, offsets, offset_cos, offset_sin, max_t, resolution_m, max_range_m, skip,
          None, None, None, 0.0, None, np.empty((1, 3), dtype=np.int64),
          out_angles, out_directions, out_ranges_m, out_hits, out_end_rc)


@numba.njit(cache=True, nogil=True)
def cast_and_mark_beams(blocking, row0, col0, heading, offsets, offset_cos, offset_sin, max_t, resolution_m,
                        max_range_m, skip, observed, predicted, coverage, free_threshold, stats, new_cells,
                        out_angles, out_directions, out_ranges_m, out_hits, out_end_rc):
    """Sensor and belief update fused in one pass (see :func:`_cast`); adds the update to ``stats``."""
    _cast(blocking, row0, col0, heading, offsets, offset_cos, offset_sin, max_t, resolution_m, max_range_m, skip,
          observed, predicted, coverage, free_threshold, stats, new_cells,
          out_angles, out_directions, out_ranges_m, out_hits, out_end_rc)


@numba.njit(cache=True, nogil=True)
def mark_beams(observed, predicted, coverage, row0, col0, directions, max_t, hits, end_rc, skip, free_threshold, stats,
               new_cells):
    """Belief update from a recorded scan: walk each beam to its end cell (hits) or to max range, marking cells
    (the newly observed ones also go to ``new_cells``, as in :func:`_cast`)."""
    height = observed.shape[0]
    width = observed.shape[1]
    flat_observed = observed.reshape(observed.size)
    n_new = 0
    for i in range(directions.shape[0]):
        if skip[i]:
            continue
        target_r = end_rc[i, 0] if hits[i] else NO_TARGET
        target_c = end_rc[i, 1] if hits[i] else NO_TARGET
        _, _, _, _, n_new = _trace_beam(None, height, width, row0, col0, directions[i, 0], directions[i, 1], max_t,
                                        target_r, target_c, flat_observed, new_cells, n_new)
    _account_new_cells(flat_observed, predicted.reshape(predicted.size), coverage.reshape(coverage.size),
                       free_threshold, new_cells, n_new, stats)
