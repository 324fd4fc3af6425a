"""Path costs from the robot over the navigator's ``cost_weights``: reachability and a Dijkstra distance field.

Conventions match the navigator: a cell is passable when its weight is finite, moves are
8-connected, and a move of length ``l`` cells between cells ``a`` and ``b`` costs
``l * (w[a] + w[b]) / 2`` (the same rule as scikit-image's ``MCP_Geometric``), times
``resolution_m`` to give metres. The Dijkstra kernel is compiled with numba and stops as
soon as the requested targets are settled, so goal selection does not pay for a whole-map pass.
"""

from __future__ import annotations

import heapq

import cv2
import numba
import numpy as np

from senseexpo_gym.errors import ConfigError, MapContentError
from senseexpo_gym.robot.path_planner import DEFAULT_ESCAPE_RADIUS_CELLS, nearest_passable_cell

#: How far (in cells) to look for a passable start when the robot's own cell is impassable (inflation can
#: cover it): the navigator's start-escape radius, so policies and navigator agree on where the robot can go.
START_SEARCH_RADIUS_CELLS = DEFAULT_ESCAPE_RADIUS_CELLS


def passable_mask(cost_weights: np.ndarray) -> np.ndarray:
    """(H, W) bool: cells the robot disk may occupy (finite weight)."""
    return np.isfinite(_check_weights(cost_weights))


def start_cell(cost_weights: np.ndarray, robot_rc: tuple[int, int]) -> tuple[int, int] | None:
    """The robot's cell when passable, else the nearest passable cell within ``START_SEARCH_RADIUS_CELLS`` (None if none)."""
    h, w = cost_weights.shape
    r, c = int(robot_rc[0]), int(robot_rc[1])
    if not (0 <= r < h and 0 <= c < w):
        return None
    if np.isfinite(cost_weights[r, c]):
        return r, c
    return nearest_passable_cell(cost_weights, (r, c), START_SEARCH_RADIUS_CELLS)


def reachable_mask(cost_weights: np.ndarray, robot_rc: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: passable cells 8-connected to the robot (empty when no passable start cell is near the robot)."""
    passable = passable_mask(cost_weights)
    start = start_cell(cost_weights, robot_rc)
    if start is None:
        return np.zeros_like(passable)
    _, labels = cv2.connectedComponents(passable.view(np.uint8), connectivity=8)
    return labels == labels[start]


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
    weights = _check_weights(cost_weights)
    if not (np.isfinite(resolution_m) and resolution_m > 0):
        raise ConfigError(f"resolution_m must be positive, got {resolution_m!r}")
    h, w = weights.shape
    field = np.full((h, w), np.inf, dtype=np.float64)
    start = start_cell(weights, robot_rc)
    if start is None:
        return field
    target_flags = np.zeros(h * w, dtype=np.bool_)
    n_targets = 0
    if targets_rc is not None:
        targets = np.asarray(targets_rc, dtype=np.int64).reshape(-1, 2)
        inside = (targets[:, 0] >= 0) & (targets[:, 0] < h) & (targets[:, 1] >= 0) & (targets[:, 1] < w)
        flat = np.unique(targets[inside, 0] * w + targets[inside, 1])
        target_flags[flat] = True
        n_targets = int(flat.size)
        if n_targets == 0:
            return field
    stop_after = (1 if stop_at_first_target else n_targets) if targets_rc is not None else -1
    _dijkstra(np.ascontiguousarray(weights, dtype=np.float64).ravel(), h, w, start[0] * w + start[1], target_flags, stop_after, field.ravel())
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


@numba.njit(cache=True, nogil=True)
def _dijkstra(weights, h, w, start, target_flags, stop_after, dist):  # pragma: no cover - compiled
    """Grid Dijkstra with a binary heap of (cost, cell); writes settled costs (in cells) into ``dist``."""
    n = h * w
    settled = np.zeros(n, dtype=np.bool_)
    tentative = np.full(n, np.inf)
    tentative[start] = 0.0
    heap = [(0.0, start)]
    remaining = stop_after
    dr = (-1, -1, -1, 0, 0, 1, 1, 1)
    dc = (-1, 0, 1, -1, 1, -1, 0, 1)
    diag = np.sqrt(2.0)
    while len(heap) > 0:
        cost, cell = heapq.heappop(heap)
        if settled[cell]:
            continue
        settled[cell] = True
        dist[cell] = cost
        if remaining > 0 and target_flags[cell]:
            remaining -= 1
            if remaining == 0:
                break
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


def _check_weights(cost_weights: np.ndarray) -> np.ndarray:
    weights = np.asarray(cost_weights)
    if weights.ndim != 2 or not np.issubdtype(weights.dtype, np.floating):
        raise MapContentError(f"cost_weights must be a 2-D float array, got shape {weights.shape} dtype {weights.dtype}")
    return weights
