"""Path costs from the robot over the navigator's ``cost_weights``: reachability and a Dijkstra distance field.

Conventions match the navigator: a cell is passable when its weight is finite, moves are
8-connected, and a move of length ``l`` cells between cells ``a`` and ``b`` costs
``l * (w[a] + w[b]) / 2`` (the same rule as scikit-image's ``MCP_Geometric``), times
``resolution_m`` to give metres. The Dijkstra kernel is compiled with numba and stops as
soon as the requested targets are settled, so goal selection does not pay for a whole-map pass.
Reachability (:func:`reachable_mask`, :func:`start_cell`) lives in :mod:`senseexpo_gym.core.frontiers`,
where the env's termination check uses it too; it is re-exported here.
"""

from __future__ import annotations

import heapq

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
    weights, start, target_of_cell = _prepare(cost_weights, robot_rc, resolution_m, targets_rc)
    field = np.full(weights.shape, np.inf, dtype=np.float64)
    if start is None or (targets_rc is not None and not (target_of_cell >= 0).any()):
        return field
    count = int((target_of_cell >= 0).sum()) if targets_rc is not None else -1
    stop_after = 1 if (stop_at_first_target and targets_rc is not None) else count
    best = np.full(3, -1.0)
    _dijkstra(weights.ravel(), weights.shape[0], weights.shape[1], start[0] * weights.shape[1] + start[1],
              target_of_cell, np.zeros(1), _MODE_COUNT, stop_after, 1.0, field.ravel(), best)
    field *= resolution_m
    return field


def path_costs_to_m(cost_weights: np.ndarray, robot_rc: tuple[int, int], resolution_m: float, targets_rc: np.ndarray) -> np.ndarray:
    """(n,) path costs in metres from the robot to each target cell (np.inf when unreachable)."""
    targets = np.asarray(targets_rc, dtype=np.int64).reshape(-1, 2)
    if targets.shape[0] == 0:
        return np.zeros(0, dtype=np.float64)
    field = path_cost_field_m(cost_weights, robot_rc, resolution_m, targets)
    h, w = field.shape
    out = np.full(targets.shape[0], np.inf)
    inside = (targets[:, 0] >= 0) & (targets[:, 0] < h) & (targets[:, 1] >= 0) & (targets[:, 1] < w)
    out[inside] = field[targets[inside, 0], targets[inside, 1]]
    return out


def best_gain_per_cost(
    cost_weights: np.ndarray,
    robot_rc: tuple[int, int],
    resolution_m: float,
    targets_rc: np.ndarray,
    gains: np.ndarray,
    min_cost_m: float,
) -> tuple[int, float, float] | None:
    """The target maximising ``gain / max(path cost, min_cost_m)``: (index, cost_m, score), or None if none is reachable.

    Exact, and usually far cheaper than costing every target: Dijkstra settles cells in cost
    order, so every target not settled yet costs at least the current cost: the search stops
    once ``max(gains) / max(current cost, min_cost_m)`` cannot beat the best score found.
    Ties go to the nearer target.
    """
    gains = np.asarray(gains, dtype=np.float64).reshape(-1)
    targets = np.asarray(targets_rc, dtype=np.int64).reshape(-1, 2)
    if gains.shape[0] != targets.shape[0]:
        raise ConfigError(f"best_gain_per_cost: {targets.shape[0]} targets but {gains.shape[0]} gains")
    if not (np.isfinite(min_cost_m) and min_cost_m > 0):
        raise ConfigError(f"min_cost_m must be positive, got {min_cost_m!r}")
    if targets.shape[0] == 0:
        return None
    # Two targets on one cell: the search can only report one, so keep the larger gain there.
    order = np.argsort(gains, kind="stable")
    weights, start, target_of_cell = _prepare(cost_weights, robot_rc, resolution_m, targets[order])
    if start is None or not (target_of_cell >= 0).any():
        return None
    target_of_cell = np.where(target_of_cell >= 0, order[np.maximum(target_of_cell, 0)], -1).astype(np.int32)
    best = np.full(3, -1.0)
    dist = np.full(weights.size, np.inf)
    _dijkstra(weights.ravel(), weights.shape[0], weights.shape[1], start[0] * weights.shape[1] + start[1],
              target_of_cell, gains, _MODE_GAIN_PER_COST, -1, min_cost_m / resolution_m, dist, best)
    if best[0] < 0:
        return None
    return int(best[0]), float(best[1] * resolution_m), float(best[2] / resolution_m)


_MODE_COUNT = 0  # stop after ``stop_after`` targets (-1: settle everything reachable)
_MODE_GAIN_PER_COST = 1  # stop when no target can beat the best gain / cost


def _prepare(cost_weights: np.ndarray, robot_rc: tuple[int, int], resolution_m: float, targets_rc: np.ndarray | None):
    """Checked weights, the search start, and a flat int32 map cell -> target index (-1 elsewhere; last wins on duplicates)."""
    weights = check_cost_weights(cost_weights)
    if not (isinstance(resolution_m, (int, float, np.floating)) and np.isfinite(resolution_m) and resolution_m > 0):
        raise ConfigError(f"resolution_m must be positive, got {resolution_m!r}")
    weights = np.ascontiguousarray(weights)
    h, w = weights.shape
    target_of_cell = np.full(h * w, -1, dtype=np.int32)
    if targets_rc is not None:
        targets = np.asarray(targets_rc, dtype=np.int64).reshape(-1, 2)
        inside = (targets[:, 0] >= 0) & (targets[:, 0] < h) & (targets[:, 1] >= 0) & (targets[:, 1] < w)
        index = np.flatnonzero(inside)
        target_of_cell[targets[index, 0] * w + targets[index, 1]] = index.astype(np.int32)
    return weights, start_cell(weights, robot_rc), target_of_cell


@numba.njit(cache=True, nogil=True)
def _dijkstra(weights, h, w, start, target_of_cell, gains, mode, stop_after, min_cost, dist, best):  # pragma: no cover - compiled
    """Grid Dijkstra with a binary heap of (cost, cell); writes settled costs (in cells) into ``dist``.

    ``best`` receives (target index, cost, gain / cost) of the best target in the gain-per-cost mode.
    """
    n = h * w
    settled = np.zeros(n, dtype=np.bool_)
    tentative = np.full(n, np.inf)
    tentative[start] = 0.0
    heap = [(0.0, start)]
    remaining = stop_after
    gain_max = 0.0
    for g in gains:
        gain_max = max(gain_max, g)
    dr = (-1, -1, -1, 0, 0, 1, 1, 1)
    dc = (-1, 0, 1, -1, 1, -1, 0, 1)
    diag = np.sqrt(2.0)
    while len(heap) > 0:
        cost, cell = heapq.heappop(heap)
        if settled[cell]:
            continue
        if mode == 1 and best[0] >= 0 and gain_max / max(cost, min_cost) <= best[2]:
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
                score = gains[target] / max(cost, min_cost)
                if best[0] < 0 or score > best[2]:
                    best[0] = target
                    best[1] = cost
                    best[2] = score
        r = cell // w
        c = cell - r * w
        wa = weights[cell]
        for k in range(8):
            rr = r + dr[k]
            cc = c + dc[k]
            if rr < 0 or rr >= h or cc < 0 or cc >= w:
                continue
            nb = rr * w + cc
            wb = weights[nb]
            if settled[nb] or not np.isfinite(wb):
                continue
            step = diag if (dr[k] != 0 and dc[k] != 0) else 1.0
            new_cost = cost + step * 0.5 * (wa + wb)
            if new_cost < tentative[nb]:
                tentative[nb] = new_cost
                heapq.heappush(heap, (new_cost, nb))
    return dist


__all__ = ["best_gain_per_cost", "passable_mask", "path_cost_field_m", "path_costs_to_m", "reachable_mask", "start_cell"]
