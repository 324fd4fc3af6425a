"""Path costs from the robot over the navigator's ``cost_weights``: reachability and a Dijkstra distance field.

Conventions match the navigator: a cell is passable when its weight is finite, moves are
8-connected, and a move of length ``l`` cells between cells ``a`` and ``b`` costs
``l * (w[a] + w[b]) / 2`` (the same rule as scikit-image's ``MCP_Geometric``), times
``resolution_m`` to give metres. The search is compiled with numba and stops as soon as the
requested targets are settled, so goal selection does not pay for a whole-map pass.

The search is Dijkstra with a bucket queue (Dial's algorithm): every move costs at least the
smallest weight, so with buckets no wider than that, every key in the lowest bucket is final and
the bucket is settled at once, without a heap. The costs are the heap's to the last bit, and
targets are taken in the heap's order (cost, then flat cell index), so every early stop and tie
ends as with a binary heap of (cost, cell). Weights whose range would need more than
``MAX_BUCKETS`` buckets (or a weight <= 0) use the binary-heap search instead.
Reachability (:func:`reachable_mask`, :func:`start_cell`) lives in :mod:`senseexpo_gym.core.reachability`,
where the env's termination check uses it too; it is re-exported here.
"""

from __future__ import annotations

import heapq
import math
from typing import NamedTuple

import numba
import numpy as np

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.core.reachability import check_cost_weights, passable_mask, reachable_mask, start_cell

def path_cost_field_m(
    cost_weights: np.ndarray,
    robot_rc: tuple[int, int],
    resolution_m: float,
    targets_rc: np.ndarray | None = None,
    stop_at_first_target: bool = False,
) -> np.ndarray:
    """(H, W) float64 path cost in metres-equivalent from the robot to every cell (np.inf where not settled).

    With ``targets_rc`` ((n, 2) int cells), the search stops once all of them are settled
    (or the first one, with ``stop_at_first_target``); cells farther than that stay inf.
    Unreachable targets make it settle the whole reachable component.
    """
    field = _cost_field_cells(cost_weights, robot_rc, resolution_m, targets_rc, stop_at_first_target)
    field *= resolution_m
    return field


def _cost_field_cells(cost_weights: np.ndarray, robot_rc: tuple[int, int], resolution_m: float, targets_rc: np.ndarray | None,
                      stop_at_first_target: bool) -> np.ndarray:
    """:func:`path_cost_field_m` in cells (before the multiplication by ``resolution_m``)."""
    weights, start, target_of_cell, present = _prepare(cost_weights, robot_rc, resolution_m, targets_rc)
    field = np.full(weights.shape, np.inf, dtype=np.float64)
    if start is None or (targets_rc is not None and len(present) == 0):
        return field
    count = len(present) if targets_rc is not None else -1
    stop_after = 1 if (stop_at_first_target and targets_rc is not None) else count
    _search(weights, start, target_of_cell, np.zeros(1), _NO_ORDER, _MODE_COUNT, stop_after, 1.0, field, -1)
    return field


def path_costs_to_m(cost_weights: np.ndarray, robot_rc: tuple[int, int], resolution_m: float, targets_rc: np.ndarray) -> np.ndarray:
    """(n,) path costs in metres from the robot to each target cell (np.inf when unreachable)."""
    targets = np.asarray(targets_rc, dtype=np.int64).reshape(-1, 2)
    if targets.shape[0] == 0:
        return np.zeros(0, dtype=np.float64)
    field = _cost_field_cells(cost_weights, robot_rc, resolution_m, targets, False)
    h, w = field.shape
    out = np.full(targets.shape[0], np.inf)
    inside = (targets[:, 0] >= 0) & (targets[:, 0] < h) & (targets[:, 1] >= 0) & (targets[:, 1] < w)
    out[inside] = field[targets[inside, 0], targets[inside, 1]] * resolution_m  # as path_cost_field_m, on the targets only
    return out


def pooled_cost_weights(cost_weights: np.ndarray, pool: int) -> np.ndarray:
    """``cost_weights`` min-pooled over ``pool`` x ``pool`` blocks (inf padding): a coarse map for many path costs.

    The minimum keeps every passage open (a block is passable when one of its cells is), so coarse costs are
    never infinite where the robot can drive; they may cut corners by up to a block.
    """
    weights = np.asarray(check_cost_weights(cost_weights), dtype=np.float32)
    if pool == 1:
        return weights
    h, w = weights.shape
    padded = np.full((-(-h // pool) * pool, -(-w // pool) * pool), np.inf, dtype=np.float32)
    padded[:h, :w] = weights
    pooled = padded[0::pool, 0::pool].copy()
    for dr in range(pool):
        for dc in range(pool):
            np.minimum(pooled, padded[dr::pool, dc::pool], out=pooled)
    return pooled


def pooled_path_costs_m(pooled: np.ndarray, pool: int, resolution_m: float, source_rc: tuple[int, int], targets_rc,
                        window_m: float | None = None) -> np.ndarray:
    """(n,) path metres on a :func:`pooled_cost_weights` map from full-resolution cell ``source_rc`` to each target cell.

    With ``window_m`` the search runs on the square of that half-width around the source only (inf beyond it, and where a
    path would leave it): a bounded search for the many short legs of a tour. np.inf where unreachable.
    """
    targets = np.asarray(targets_rc, dtype=np.int64).reshape(-1, 2)
    if targets.shape[0] == 0:
        return np.zeros(0)
    targets = targets // pool
    src = (int(source_rc[0]) // pool, int(source_rc[1]) // pool)
    if not np.isfinite(pooled[src]):  # a source block pooled with only walls: stand on it anyway
        pooled = pooled.copy()
        pooled[src] = 1.0
    coarse_m = resolution_m * pool
    if window_m is None:
        return path_costs_to_m(pooled, src, coarse_m, targets)
    half = int(math.ceil(window_m / coarse_m))
    r0, c0 = max(src[0] - half, 0), max(src[1] - half, 0)
    r1, c1 = min(src[0] + half + 1, pooled.shape[0]), min(src[1] + half + 1, pooled.shape[1])
    out = np.full(len(targets), np.inf)
    inside = (targets[:, 0] >= r0) & (targets[:, 0] < r1) & (targets[:, 1] >= c0) & (targets[:, 1] < c1)
    if inside.any():
        out[inside] = path_costs_to_m(pooled[r0:r1, c0:c1], (src[0] - r0, src[1] - c0), coarse_m, targets[inside] - np.array([r0, c0]))
    return out


class BestGainPerCost(NamedTuple):
    """The answer of :func:`best_gain_per_cost`.

    Attributes:
        index: the best target's index.
        cost_m: its path cost (metres).
        score: its ``gain / max(cost_m, min_cost_m)``.
        also_cost_m: the path cost to ``also_cost_rc`` (metres; inf when not asked for or unreachable).
    """

    index: int
    cost_m: float
    score: float
    also_cost_m: float = math.inf


def best_gain_per_cost(
    cost_weights: np.ndarray,
    robot_rc: tuple[int, int],
    resolution_m: float,
    targets_rc: np.ndarray,
    gains: np.ndarray,
    min_cost_m: float,
    also_cost_rc: tuple[int, int] | None = None,
) -> BestGainPerCost | None:
    """The target maximising ``gain / max(path cost, min_cost_m)``, or None if none is reachable.

    Exact, and usually far cheaper than costing every target: Dijkstra settles cells in cost
    order, so every target not settled yet costs at least the current cost: the search stops
    once ``max(gains) / max(current cost, min_cost_m)`` cannot beat the best score found (and
    ``also_cost_rc``, a cell whose cost the caller needs too, is settled). Ties go to the nearer
    target (then the smaller flat cell index).
    """
    gains = np.asarray(gains, dtype=np.float64).reshape(-1)
    targets = np.asarray(targets_rc, dtype=np.int64).reshape(-1, 2)
    if gains.shape[0] != targets.shape[0]:
        raise ConfigError(f"best_gain_per_cost: {targets.shape[0]} targets but {gains.shape[0]} gains")
    if not (np.isfinite(min_cost_m) and min_cost_m > 0):
        raise ConfigError(f"min_cost_m must be positive, got {min_cost_m!r}")
    if targets.shape[0] == 0:
        return None
    # Two targets on one cell: the search can only report one, so keep the larger gain there (the last one written).
    order = np.argsort(gains, kind="stable")
    weights, start, target_of_cell, present = _prepare(cost_weights, robot_rc, resolution_m, targets[order], order)
    if start is None or len(present) == 0:
        return None
    # The search bounds what the targets it has not settled yet could score by the largest gain among them.
    by_gain = present[np.argsort(-gains[present], kind="stable")].astype(np.int64)
    h, w = weights.shape
    also = -1
    if also_cost_rc is not None and 0 <= int(also_cost_rc[0]) < h and 0 <= int(also_cost_rc[1]) < w:
        also = int(also_cost_rc[0]) * w + int(also_cost_rc[1])
    dist = np.empty(weights.shape)  # the search writes the cells it settles; only ``also`` is read
    if also >= 0:
        dist.flat[also] = np.inf  # stays inf when the search never settles it
    best = _search(weights, start, target_of_cell, gains, by_gain, _MODE_GAIN_PER_COST, -1, min_cost_m / resolution_m, dist, also)
    if best[0] < 0:
        return None
    also_cost_m = float(dist.flat[also] * resolution_m) if also >= 0 else math.inf
    return BestGainPerCost(int(best[0]), float(best[1] * resolution_m), float(best[2] / resolution_m), also_cost_m)


_MODE_COUNT = 0  # stop after ``stop_after`` targets (-1: settle everything reachable)
_MODE_GAIN_PER_COST = 1  # stop when no target can beat the best gain / cost

#: The most buckets the bucket queue may use (about ``sqrt(2) * max weight / min weight``); beyond, the heap search.
MAX_BUCKETS = 1 << 12


#: ``by_gain`` of the counting mode (unused there).
_NO_ORDER = np.zeros(0, dtype=np.int64)


def _search(weights: np.ndarray, start: tuple[int, int], target_of_cell: np.ndarray, gains: np.ndarray, by_gain: np.ndarray,
            mode: int, stop_after: int, min_cost: float, dist: np.ndarray, also_cell: int) -> np.ndarray:
    """Search from ``start``, writing settled costs (in cells) into ``dist``; returns ``best`` (see :func:`_dijkstra`)."""
    h, w = weights.shape
    flat, flat_dist = weights.ravel(), dist.ravel()
    best = np.full(3, -1.0)
    lowest, highest = _positive_finite_range(flat)
    buckets = 0
    if lowest > 0:
        width = 2.0 ** math.floor(math.log2(lowest))  # a power of two: bucket bounds and key / width are exact
        # The longest move (diagonal between two highest weights) spans this many buckets, plus the current one.
        needed = int(math.ceil(math.sqrt(2.0) * highest / width * (1.0 + 1e-9))) + 2
        buckets = 1 << (needed - 1).bit_length()
    if 0 < buckets <= MAX_BUCKETS:
        _dial(flat, h, w, start[0] * w + start[1], target_of_cell, gains, by_gain, mode, stop_after, min_cost, also_cell,
              flat_dist, best, width, buckets)
    else:
        _dijkstra(flat, h, w, start[0] * w + start[1], target_of_cell, gains, by_gain, mode, stop_after, min_cost, also_cell,
                  flat_dist, best)
    return best


def _positive_finite_range(flat: np.ndarray) -> tuple[float, float]:
    """(smallest, largest) finite weight, or (0, 0) when some weight is <= 0 (or a negative NaN) or none is finite.

    Read from the IEEE-754 bit patterns: positive floats order as their bits do as integers,
    +inf above every finite one, and a vectorised integer min / max takes 0.04 ms on a 586K-cell
    map where a float loop with ``isfinite`` branches takes 0.6 to 4 ms.
    """
    int_type = np.int32 if flat.dtype == np.float32 else np.int64
    inf_bits = int_type(np.array(np.inf, dtype=flat.dtype).view(int_type))
    low_bits, high_bits = _bits_range(np.ascontiguousarray(flat).view(int_type), inf_bits)
    if low_bits <= 0 or low_bits >= inf_bits:  # a weight <= 0 (negative floats have negative bits), or none finite
        return 0.0, 0.0
    return float(np.array(low_bits, int_type).view(flat.dtype)), float(np.array(high_bits, int_type).view(flat.dtype))


@numba.njit(cache=True, nogil=True)
def _bits_range(bits, inf_bits):  # pragma: no cover - compiled
    """(min of every bit pattern, max of those below ``inf_bits``) of float weights viewed as integers."""
    low = inf_bits
    high = inf_bits - inf_bits - 1
    for i in range(bits.shape[0]):
        b = bits[i]
        low = min(low, b)
        high = max(high, b if b < inf_bits else inf_bits - inf_bits - 1)
    return low, high


def _prepare(cost_weights: np.ndarray, robot_rc: tuple[int, int], resolution_m: float, targets_rc: np.ndarray | None,
             indices: np.ndarray | None = None):
    """Checked weights, the search start, a flat int32 map cell -> target index (-1 elsewhere; the last target on a cell
    wins) and the indices that own their cell (sorted). ``indices`` numbers the targets (default 0, 1, ...)."""
    weights = check_cost_weights(cost_weights)
    if not (isinstance(resolution_m, (int, float, np.floating)) and np.isfinite(resolution_m) and resolution_m > 0):
        raise ConfigError(f"resolution_m must be positive, got {resolution_m!r}")
    weights = np.ascontiguousarray(weights, dtype=weights.dtype if weights.dtype in (np.float32, np.float64) else np.float64)
    h, w = weights.shape
    target_of_cell = np.full(h * w, -1, dtype=np.int32)
    present = np.zeros(0, dtype=np.int64)
    if targets_rc is not None:
        targets = np.asarray(targets_rc, dtype=np.int64).reshape(-1, 2)
        inside = (targets[:, 0] >= 0) & (targets[:, 0] < h) & (targets[:, 1] >= 0) & (targets[:, 1] < w)
        where = np.flatnonzero(inside)
        number = (np.arange(len(targets)) if indices is None else np.asarray(indices, dtype=np.int64))[where]
        cells = targets[where, 0] * w + targets[where, 1]
        target_of_cell[cells] = number.astype(np.int32)
        present = np.unique(target_of_cell[cells]).astype(np.int64)
    return weights, start_cell(weights, robot_rc), target_of_cell, present


#: The 8 moves (row, column offsets) and half their lengths: a move costs ``_HALF_STEP[k] * (w[a] + w[b])``.
_DR = (-1, -1, -1, 0, 0, 1, 1, 1)
_DC = (-1, 0, 1, -1, 1, -1, 0, 1)
_HALF_STEP = tuple(math.sqrt(2.0) * 0.5 if dr != 0 and dc != 0 else 0.5 for dr, dc in zip(_DR, _DC))


@numba.njit(cache=True, nogil=True, inline="always")
def _move(weights, r, c, k, h, w, weight_here):  # pragma: no cover - compiled
    """(flat neighbour, cost) of move ``k`` from cell (r, c) of weight ``weight_here``; (-1, inf) off the map or impassable."""
    rr = r + _DR[k]
    cc = c + _DC[k]
    if rr < 0 or rr >= h or cc < 0 or cc >= w:
        return -1, np.inf
    nb = rr * w + cc
    weight_there = weights[nb]
    if not np.isfinite(weight_there):
        return -1, np.inf
    return nb, _HALF_STEP[k] * (weight_here + weight_there)


@numba.njit(cache=True, nogil=True, inline="always")
def _score_target(target, cost, gains, min_cost, best, done, by_gain, bound_at):  # pragma: no cover - compiled
    """Gain-per-cost mode, a target settled at ``cost``: it replaces ``best`` when it scores strictly more, and the
    bound moves to the largest gain not settled yet; returns (the bound's index in ``by_gain``, that gain)."""
    score = gains[target] / max(cost, min_cost)
    if best[0] < 0 or score > best[2]:
        best[0] = target
        best[1] = cost
        best[2] = score
    done[target] = True
    while bound_at < by_gain.shape[0] and done[by_gain[bound_at]]:
        bound_at += 1
    return bound_at, (gains[by_gain[bound_at]] if bound_at < by_gain.shape[0] else 0.0)


@numba.njit(cache=True, nogil=True)
def _dijkstra(weights, h, w, start, target_of_cell, gains, by_gain, mode, stop_after, min_cost, also_cell, dist, best):  # pragma: no cover - compiled
    """Grid Dijkstra with a binary heap of (cost, cell); writes settled costs (in cells) into ``dist``.

    ``best`` receives (target index, cost, gain / cost) of the best target in the gain-per-cost mode,
    which also settles ``also_cell`` (a flat index; -1 for none) before it stops. There ``by_gain``
    lists the targets by decreasing gain: the first one not settled yet bounds what the rest can score.
    """
    n = h * w
    settled = np.zeros(n, dtype=np.bool_)
    tentative = np.full(n, np.inf)
    tentative[start] = 0.0
    heap = [(0.0, start)]
    remaining = stop_after
    done = np.zeros(gains.shape[0], dtype=np.bool_)
    bound_at = 0  # by_gain[bound_at] is the unsettled target of the largest gain
    gain_max = gains[by_gain[0]] if by_gain.shape[0] > 0 else 0.0
    while len(heap) > 0:
        cost, cell = heapq.heappop(heap)
        if settled[cell]:
            continue
        if mode == 1 and best[0] >= 0 and gain_max / max(cost, min_cost) <= best[2] and (also_cell < 0 or settled[also_cell]):
            break
        settled[cell] = True
        dist[cell] = cost
        target = target_of_cell[cell]
        if target >= 0:
            if mode == 0 and remaining > 0:
                remaining -= 1
                if remaining == 0:
                    break
            elif mode == 1:
                bound_at, gain_max = _score_target(target, cost, gains, min_cost, best, done, by_gain, bound_at)
        r = cell // w
        c = cell - r * w
        wa = weights[cell]
        for k in range(8):
            nb, move_cost = _move(weights, r, c, k, h, w, wa)
            if nb < 0 or settled[nb]:
                continue
            new_cost = cost + move_cost
            if new_cost < tentative[nb]:
                tentative[nb] = new_cost
                heapq.heappush(heap, (new_cost, nb))
    return dist


@numba.njit(cache=True, nogil=True)
def _dial(weights, h, w, start, target_of_cell, gains, by_gain, mode, stop_after, min_cost, also_cell, dist, best, width, n_buckets):  # pragma: no cover - compiled
    """:func:`_dijkstra` with a bucket queue: the same ``dist`` and ``best``, bucket by bucket.

    Bucket ``k`` holds the queued cells with key in ``[k * width, (k + 1) * width)``; ``width`` is
    a power of two no larger than the smallest move cost, so settling a cell can only queue cells
    in later buckets and the lowest bucket's keys are final. ``n_buckets`` (a power of two) slots
    cover the keys in the queue at once (a circular array); each slot is a doubly linked list so
    a cell whose key drops moves between buckets in O(1). The targets of a bucket are handled in
    (cost, cell) order, the order a heap of (cost, cell) pops them.
    """
    n = h * w
    state = np.zeros(n, dtype=np.uint8)  # 0 never queued, 1 queued, 2 settled
    key = np.empty(n)  # tentative cost of a queued or settled cell
    next_in_bucket = np.empty(n, dtype=np.int32)
    prev_in_bucket = np.empty(n, dtype=np.int32)
    first_in_bucket = np.full(n_buckets, -1, dtype=np.int32)
    batch = np.empty(n, dtype=np.int32)
    batch_targets = np.empty(16, dtype=np.int32)
    slot_mask = n_buckets - 1
    inv_width = 1.0 / width
    key[start] = 0.0
    state[start] = 1
    next_in_bucket[start] = -1
    prev_in_bucket[start] = -1
    first_in_bucket[0] = start
    queued = 1
    remaining = stop_after
    done = np.zeros(gains.shape[0], dtype=np.bool_)
    bound_at = 0
    gain_max = gains[by_gain[0]] if by_gain.shape[0] > 0 else 0.0
    bucket = 0  # absolute index of the lowest bucket
    while queued > 0:
        while first_in_bucket[bucket & slot_mask] < 0:
            bucket += 1
        slot = bucket & slot_mask
        if mode == 1 and best[0] >= 0 and gain_max / max(bucket * width, min_cost) <= best[2] and (also_cell < 0 or state[also_cell] == 2):
            break  # no cell left costs less than this bucket's lower bound
        size = 0
        n_targets = 0
        cell = first_in_bucket[slot]
        first_in_bucket[slot] = -1
        while cell >= 0:
            batch[size] = cell
            size += 1
            state[cell] = 2
            if target_of_cell[cell] >= 0:
                if n_targets == batch_targets.shape[0]:
                    grown = np.empty(2 * n_targets, dtype=np.int32)
                    grown[:n_targets] = batch_targets
                    batch_targets = grown
                batch_targets[n_targets] = cell
                n_targets += 1
            cell = next_in_bucket[cell]
        queued -= size
        stop_cost = np.inf
        stop_cell = -1
        if n_targets > 0:
            for i in range(1, n_targets):  # insertion sort by (cost, cell): a bucket holds few targets
                t = batch_targets[i]
                j = i - 1
                while j >= 0 and (key[batch_targets[j]] > key[t] or (key[batch_targets[j]] == key[t] and batch_targets[j] > t)):
                    batch_targets[j + 1] = batch_targets[j]
                    j -= 1
                batch_targets[j + 1] = t
            for i in range(n_targets):
                t = batch_targets[i]
                cost = key[t]
                if mode == 0 and remaining > 0:
                    remaining -= 1
                    if remaining == 0:
                        stop_cost = cost
                        stop_cell = t
                        break
                elif mode == 1:
                    bound_at, gain_max = _score_target(target_of_cell[t], cost, gains, min_cost, best, done, by_gain, bound_at)
        for i in range(size):
            cell = batch[i]
            cost = key[cell]
            if stop_cell >= 0 and (cost > stop_cost or (cost == stop_cost and cell > stop_cell)):
                continue  # the heap would pop it after the last target: not settled
            dist[cell] = cost
        if stop_cell >= 0:
            break
        for i in range(size):
            cell = batch[i]
            cost = key[cell]
            r = cell // w
            c = cell - r * w
            wa = weights[cell]
            for k in range(8):
                nb, move_cost = _move(weights, r, c, k, h, w, wa)
                if nb < 0:
                    continue
                nb_state = state[nb]
                if nb_state == 2:
                    continue
                new_cost = cost + move_cost
                if nb_state == 1:
                    if new_cost >= key[nb]:
                        continue
                    before, after = prev_in_bucket[nb], next_in_bucket[nb]  # unlink from its bucket
                    if before >= 0:
                        next_in_bucket[before] = after
                    else:
                        first_in_bucket[int(key[nb] * inv_width) & slot_mask] = after
                    if after >= 0:
                        prev_in_bucket[after] = before
                else:
                    state[nb] = 1
                    queued += 1
                key[nb] = new_cost
                target_slot = int(new_cost * inv_width) & slot_mask
                head = first_in_bucket[target_slot]
                next_in_bucket[nb] = head
                prev_in_bucket[nb] = -1
                if head >= 0:
                    prev_in_bucket[head] = nb
                first_in_bucket[target_slot] = nb
        bucket += 1
    return dist


__all__ = ["BestGainPerCost", "best_gain_per_cost", "passable_mask", "path_cost_field_m", "path_costs_to_m", "reachable_mask", "start_cell"]
