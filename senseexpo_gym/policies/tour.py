"""The visiting order of exploration viewpoints: an open asymmetric TSP solved by LKH-3, refined for gain.

Both tour planners (:mod:`senseexpo_gym.policies.senseexpo_tour`, and the benchmark-only known-map
ceiling :mod:`senseexpo_gym.policies.known_map_tour`) order their viewpoints here.

**The route.** Node 0 is the robot, nodes ``1..n`` the viewpoints, ``costs_m[i, j]`` the path
cost in metres from ``i`` to ``j``. The robot does not return, so the tour is an *open* path from
node 0: the asymmetric TSP with every cost back to node 0 set to zero. :func:`open_tour_order`
solves it with LKH-3 (the ``elkai`` package: a maintained binding of Helsgaun's LKH-3, which solves
asymmetric instances directly; deterministic; see ``docs/results`` for its timing), on costs in
whole centimetres (LKH takes integers).

**Gain.** A tour of minimum length is what finishes exploration soonest, but it may spend the first
minutes on small pockets while a large room waits. :func:`route_objective` scores a route by both:
the mean arrival time (metres) over the viewpoints weighted by their expected gain, plus
``finish_weight`` times the route's length. :func:`refine_for_gain` improves LKH's order on that
objective by relocating single viewpoints (or-opt moves, first improvement), so the solver's
global order stays, and only what the gains change moves. ``finish_weight`` large keeps the
shortest route; 0 races for gain and ignores the way back.
"""

from __future__ import annotations

import itertools

import numba
import numpy as np

from senseexpo_gym.errors import ConfigError

#: Cost units LKH-3 sees: costs in metres are rounded to whole centimetres.
LKH_UNITS_PER_M = 100.0
#: Stand-in for an unreachable leg (metres): large, but far from integer overflow in LKH.
UNREACHABLE_COST_M = 1.0e5
#: LKH-3's MAX_TRIALS and INITIAL_PERIOD for :func:`solve_atsp` (see there).
LKH_MAX_TRIALS = 5
LKH_INITIAL_PERIOD = 5
#: Instances of at most this many nodes run with LKH-3's default parameters (they are fast there).
LKH_DEFAULTS_UP_TO = 16
#: Routes of at most this many viewpoints are ordered exactly by enumeration (LKH needs 3 nodes).
EXACT_MAX_VIEWPOINTS = 2


def check_cost_matrix(costs_m: np.ndarray) -> np.ndarray:
    """The (n + 1, n + 1) float64 cost matrix, or a :class:`ConfigError` naming what is wrong with it."""
    costs = np.asarray(costs_m, dtype=np.float64)
    if costs.ndim != 2 or costs.shape[0] != costs.shape[1] or costs.shape[0] < 1:
        raise ConfigError(f"tour costs must be a square (n + 1, n + 1) matrix with the robot as node 0, got shape {costs.shape}")
    if np.isnan(costs).any() or (costs < 0).any():
        raise ConfigError("tour costs must be >= 0 metres (np.inf for an unreachable leg), got NaN or a negative cost")
    return costs


def open_tour_order(costs_m: np.ndarray, runs: int = 1, max_trials: int | None = LKH_MAX_TRIALS) -> np.ndarray:
    """The visiting order (node indices ``1..n``, node 0 = the robot first and left out) of the shortest open route.

    ``costs_m`` may be asymmetric; infinite legs cost :data:`UNREACHABLE_COST_M`. ``runs`` and ``max_trials`` are
    LKH-3's RUNS and MAX_TRIALS (None = LKH's default, one trial per node); see :func:`solve_atsp`.
    """
    costs = check_cost_matrix(costs_m)
    n = costs.shape[0] - 1
    if n <= EXACT_MAX_VIEWPOINTS:
        orders = [np.array(p, dtype=np.int64) for p in itertools.permutations(range(1, n + 1))]
        return min(orders, key=lambda o: route_length_m(costs, o)) if orders else np.zeros(0, dtype=np.int64)
    units = np.rint(np.minimum(costs, UNREACHABLE_COST_M) * LKH_UNITS_PER_M).astype(np.int64)
    units[:, 0] = 0  # the open path: returning to the robot is free
    np.fill_diagonal(units, 0)
    tour = solve_atsp(units, runs, max_trials)
    start = tour.index(0)
    return np.asarray(tour[start + 1 :] + tour[:start], dtype=np.int64)


def solve_atsp(units: np.ndarray, runs: int = 1, max_trials: int | None = LKH_MAX_TRIALS) -> list[int]:
    """LKH-3's closed tour (each node once, 0-based) of the integer ATSP ``units``.

    elkai's public ``DistanceMatrix.solve_tsp`` sets only RUNS; LKH's own parameters go through the same entry point
    it uses (``elkai._elkai.solve_problem``, a TSPLIB problem and an LKH parameter text). Above
    :data:`LKH_DEFAULTS_UP_TO` nodes, ``INITIAL_PERIOD`` and ``MAX_TRIALS`` bound the subgradient ascent and the
    trials: on random 30-45-node instances the tours came out within 2 % of LKH's defaults at a third to a seventh of
    the time; smaller instances keep the defaults, which were optimal on all 300 random 3-8-node ones checked by
    enumeration (the bounded ascent was not on 2). LKH's fixed seed makes the answer deterministic.
    """
    from elkai import _elkai

    params = f"RUNS = {int(runs)}\nPROBLEM_FILE = :stdin:\n"
    if max_trials is not None and len(units) > LKH_DEFAULTS_UP_TO:
        params += f"MAX_TRIALS = {int(max_trials)}\nINITIAL_PERIOD = {LKH_INITIAL_PERIOD}\n"
    rows = "\n".join(" ".join(map(str, row)) for row in np.asarray(units, dtype=np.int64).tolist())
    problem = (f"TYPE : ATSP\nDIMENSION : {len(units)}\nEDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_FORMAT : FULL_MATRIX\n"
               f"EDGE_WEIGHT_SECTION\n{rows}\n")
    return [int(i) - 1 for i in _elkai.solve_problem(params, problem)]


def route_length_m(costs_m: np.ndarray, order: np.ndarray) -> float:
    """Metres along the route from node 0 through ``order``."""
    nodes = np.concatenate(([0], np.asarray(order, dtype=np.int64)))
    return float(np.sum(np.asarray(costs_m)[nodes[:-1], nodes[1:]]))


def route_objective(costs_m: np.ndarray, order: np.ndarray, gains: np.ndarray, finish_weight: float) -> float:
    """Gain-weighted mean arrival (metres) over the route plus ``finish_weight`` x its length (lower is better).

    ``gains[k]`` is node ``k``'s expected gain (node 0's is ignored); with all gains zero only the length counts.
    """
    return float(_objective(np.asarray(costs_m, dtype=np.float64), np.asarray(order, dtype=np.int64),
                            np.asarray(gains, dtype=np.float64), float(finish_weight)))


def refine_for_gain(costs_m: np.ndarray, order: np.ndarray, gains: np.ndarray, finish_weight: float, max_passes: int = 20) -> np.ndarray:
    """``order`` improved on :func:`route_objective` by single-viewpoint relocations until none helps (or ``max_passes``)."""
    costs = np.minimum(check_cost_matrix(costs_m), UNREACHABLE_COST_M)
    order = np.array(order, dtype=np.int64)
    if len(order) < 2:
        return order
    _relocate(costs, order, np.asarray(gains, dtype=np.float64), float(finish_weight), int(max_passes))
    return order


@numba.njit(cache=True, nogil=True)
def _objective(costs, order, gains, finish_weight):  # pragma: no cover - compiled
    t = 0.0
    weighted = 0.0
    total_gain = 0.0
    previous = 0
    for k in range(order.shape[0]):
        node = order[k]
        t += costs[previous, node]
        weighted += gains[node] * t
        total_gain += gains[node]
        previous = node
    mean_arrival = weighted / total_gain if total_gain > 0 else 0.0
    return mean_arrival + finish_weight * t


@numba.njit(cache=True, nogil=True)
def _removed(costs, order, gains, i, rest, arrival, suffix_gain):  # pragma: no cover - compiled
    """``rest`` = ``order`` without position ``i``; ``arrival[p]`` = metres to ``rest[p - 1]`` (``arrival[0]`` = 0 at the
    robot); ``suffix_gain[p]`` = the gain of ``rest[p - 1:]``; returns the gain-weighted arrival sum of ``rest``."""
    n = order.shape[0]
    k = 0
    for m in range(n):
        if m != i:
            rest[k] = order[m]
            k += 1
    previous = 0
    weighted = 0.0
    arrival[0] = 0.0
    for p in range(n - 1):
        arrival[p + 1] = arrival[p] + costs[previous, rest[p]]
        weighted += gains[rest[p]] * arrival[p + 1]
        previous = rest[p]
    suffix_gain[n] = 0.0
    for p in range(n - 2, -1, -1):
        suffix_gain[p + 1] = suffix_gain[p + 2] + gains[rest[p]]
    return weighted


@numba.njit(cache=True, nogil=True)
def _relocate(costs, order, gains, finish_weight, max_passes):  # pragma: no cover - compiled
    """Or-opt in place: move one node to another position whenever that lowers the objective (first improvement).

    For each node removed, every reinsertion is scored in O(1) from the shortened route's arrival times and suffix
    gains (a reinsertion delays everything after it by the same detour), so a pass costs O(n^2), not O(n^3): the
    ceiling's routes hold hundreds of viewpoints. The moves tried, and taken, are those of rebuilding each trial route.
    """
    n = order.shape[0]
    best = _objective(costs, order, gains, finish_weight)
    total_gain = 0.0
    for k in range(n):
        total_gain += gains[order[k]]
    rest = np.empty(n - 1, dtype=order.dtype)
    arrival = np.empty(n, dtype=np.float64)
    suffix_gain = np.empty(n + 1, dtype=np.float64)
    for _ in range(max_passes):
        improved = False
        for i in range(n):
            node = order[i]
            weighted = _removed(costs, order, gains, i, rest, arrival, suffix_gain)
            for j in range(n):
                if i == j:
                    continue
                # insert after rest[j - 1] (the robot for j == 0), before rest[j] (none for j == n - 1)
                before = 0 if j == 0 else rest[j - 1]
                reach = arrival[j] + costs[before, node]
                if j < n - 1:
                    detour = costs[before, node] + costs[node, rest[j]] - costs[before, rest[j]]
                    length = arrival[n - 1] + detour
                    numerator = weighted + gains[node] * reach + detour * suffix_gain[j + 1]
                else:
                    length = reach
                    numerator = weighted + gains[node] * reach
                value = (numerator / total_gain if total_gain > 0 else 0.0) + finish_weight * length
                if value < best - 1e-9:
                    k = 0  # take the move: order = rest with node at position j
                    for m in range(n - 1):
                        if k == j:
                            order[k] = node
                            k += 1
                        order[k] = rest[m]
                        k += 1
                    if k == j:
                        order[k] = node
                    best = _objective(costs, order, gains, finish_weight)
                    improved = True
                    node = order[i]
                    weighted = _removed(costs, order, gains, i, rest, arrival, suffix_gain)
        if not improved:
            break
    return best
