"""The robot's belief: the observed map built from lidar scans and the fused predicted map.

Two (H, W) layers in the ground-truth grid's frame:

* ``observed`` - uint8 codes FREE / UNKNOWN / OCCUPIED of what the lidar has seen (the paper's
  global observation map, "only ground-truth information from the sensor"). Update rule: a
  scan marks every cell its beams cross before the hit FREE and the hit cell OCCUPIED; only
  UNKNOWN cells change, so a cell once observed keeps its first observation. Because the
  update walks the noise-free ground-truth rays (range noise and dropout only affect the
  reported ranges; dropped beams add nothing), observations never conflict and a wall cell
  is never marked free.
* ``predicted`` - float32 occupancy probabilities: 0.5 where nothing is known, the newest local
  prediction where one was fused (:func:`fuse_newest_prediction`), and certain (0.0 free,
  1.0 occupied) wherever a cell is observed. ``was_predicted`` marks the cells any fused
  prediction covered, so a never-predicted cell (prior 0.5) is not mistaken for a cell the
  predictor called uncertain; ``prediction_count`` counts the fusions.

Every change is announced once, as a :class:`BeliefChange`, to the subscribers
(:meth:`BeliefMap.subscribe`: the env's cost map / navigator, frontier tracker, metrics and
overview), so no caller hands windows around by hand.

Counters kept incrementally (never a full-map pass per step): observed cells, observed
coverage-region cells, and coverage-region cells that are *predicted free* (probability below
``free_probability_threshold``, by default :data:`PRED_FREE_BELOW` = 0.10, the paper's threshold; observed free cells
have probability 0 so they count).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol, Sequence

import numba
import numpy as np

from senseexpo_gym.core import raycast
from senseexpo_gym.core.frame import GridFrame
from senseexpo_gym.core.grid import EMPTY_WINDOW, FREE, OCCUPIED, UNKNOWN, CellWindow, OccupancyGrid, Pose
from senseexpo_gym.core.scan import BeamCast, LidarScan
from senseexpo_gym.errors import ConfigError, PredictorError

#: Prior occupancy probability of a cell nothing is known about.
PRIOR_PROBABILITY = 0.5
#: A probability's image byte is ``round(255 p)`` computed in float32 and rounded half to even, as
#: ``cv2.convertScaleAbs(p, alpha=255)`` gives it: the observation's predicted window and the overview use it.
PROBABILITY_BYTE_SCALE = np.float32(255.0)
#: The paper's thresholds on a predicted occupancy probability p, used everywhere (belief counters, metrics,
#: planners): p < PRED_FREE_BELOW is predicted free, p > PRED_OBSTACLE_ABOVE predicted obstacle, between them uncertain.
PRED_FREE_BELOW = 0.10
PRED_OBSTACLE_ABOVE = 0.90





class BeliefUpdate(NamedTuple):
    """What one scan integration changed, for callers that keep their own counters incrementally.

    Attributes:
        window: bounding window of every cell whose observed code (and predicted value) changed.
        newly_observed_cells: cells that went from UNKNOWN to observed.
        newly_free_cells / newly_occupied_cells: the same split by the code observed.
        newly_observed_coverage_cells: newly observed cells inside the coverage region.
        predicted_free_coverage_delta: change of ``BeliefMap.predicted_free_coverage_cells``.
    """

    window: CellWindow
    newly_observed_cells: int
    newly_free_cells: int
    newly_occupied_cells: int
    newly_observed_coverage_cells: int
    predicted_free_coverage_delta: int


def fuse_newest_prediction(predicted: np.ndarray, observed: np.ndarray, probabilities: np.ndarray) -> None:
    """The one fusion rule: every still-unobserved cell takes the newest local prediction, in place.

    Follows SenseExpo (Sec. Problem Definition): the global predicted map is built by
    concatenating the local predicted maps over time, so a newer prediction replaces an older
    one; observed cells keep their certain 0/1 value. All three arrays cover the same window.
    """
    np.copyto(predicted, probabilities, where=observed == UNKNOWN)


class BeliefChange(NamedTuple):
    """One change of the belief, as its subscribers receive it.

    Attributes:
        window: bounding window of every changed cell.
        observed_changed: True after a scan (observed codes changed, and so did ``predicted`` on
            those cells); False after a fused prediction (only ``predicted`` changed).
        belief: the belief map, to read its (read-only) ``observed`` / ``predicted`` layers.
        new_cells: after a scan, the flat indices (``row * W + col``, int64, read-only) of exactly the
            cells it observed for the first time, so a subscriber can touch those cells instead of
            scanning the whole window; None after a prediction. Valid during the announcement only
            (the buffer is reused by the next scan).
    """

    window: CellWindow
    observed_changed: bool
    belief: "BeliefMap"
    new_cells: np.ndarray | None = None


class BeliefSubscriber(Protocol):
    """Anything that keeps its own state in step with the belief (cost map, frontiers, metrics, overview)."""

    def on_belief_change(self, change: BeliefChange) -> None: ...


class BeliefMap:
    """Observed and predicted layers of one episode, with incremental counters (see the module docstring)."""

    def __init__(self, shape: tuple[int, int], resolution_m: float, origin_m: tuple[float, float] = (0.0, 0.0),
                 coverage_mask: np.ndarray | None = None,
                 free_probability_threshold: float = PRED_FREE_BELOW) -> None:
        try:
            h, w = (int(s) for s in shape)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"BeliefMap shape must be (height, width) integers, got {shape!r}") from exc
        if h < 1 or w < 1:
            raise ConfigError(f"BeliefMap shape must be positive, got {shape!r}")
        if not (isinstance(resolution_m, (int, float, np.number)) and math.isfinite(resolution_m) and resolution_m > 0):
            raise ConfigError(f"BeliefMap resolution_m must be a positive number, got {resolution_m!r}")
        try:
            origin = (float(origin_m[0]), float(origin_m[1]))
        except (TypeError, ValueError, IndexError) as exc:
            raise ConfigError(f"BeliefMap origin_m must be (x, y) in metres, got {origin_m!r}") from exc
        if not all(math.isfinite(v) for v in origin):
            raise ConfigError(f"BeliefMap origin_m must be finite, got {origin_m!r}")
        thr = free_probability_threshold
        if not (isinstance(thr, (int, float, np.number)) and 0.0 < thr <= 1.0):
            raise ConfigError(f"BeliefMap free_probability_threshold must be in (0, 1], got {thr!r}")
        if coverage_mask is None:
            coverage = np.zeros((h, w), dtype=bool)
        else:
            coverage = np.asarray(coverage_mask)
            if coverage.shape != (h, w) or coverage.dtype != bool:
                raise ConfigError(f"BeliefMap coverage_mask must be a bool array of shape {(h, w)}, "
                                  f"got {coverage.dtype} {coverage.shape}")
            coverage = np.ascontiguousarray(coverage).copy()
        coverage.setflags(write=False)

        self.shape = (h, w)
        self.resolution_m = float(resolution_m)
        self.origin_m = origin
        self.frame = GridFrame(self.shape, self.resolution_m, origin)
        self.free_probability_threshold = float(thr)
        self.coverage_mask = coverage
        self.coverage_cells = int(np.count_nonzero(coverage))
        self._observed = np.empty((h, w), dtype=np.uint8)
        self._predicted = np.empty((h, w), dtype=np.float32)
        self._observed_view = self._observed.view()
        self._observed_view.setflags(write=False)
        self._predicted_view = self._predicted.view()
        self._predicted_view.setflags(write=False)
        self._was_predicted = np.empty((h, w), dtype=bool)
        self._was_predicted_view = self._was_predicted.view()
        self._was_predicted_view.setflags(write=False)
        self._subscribers: list[BeliefSubscriber] = []
        self._new_cells = raycast.new_cells_buffer(1)  # grown on demand by _new_cells_for
        self.reset()

    @classmethod
    def for_grid(cls, grid: OccupancyGrid, with_coverage: bool = True,
                 free_probability_threshold: float = PRED_FREE_BELOW) -> "BeliefMap":
        """An empty belief in ``grid``'s frame, counting coverage over ``grid.coverage`` when asked."""
        return cls(grid.shape, grid.resolution_m, grid.origin_m, grid.coverage if with_coverage else None,
                   free_probability_threshold)

    def reset(self) -> None:
        """Forget everything (all UNKNOWN, prior 0.5), reusing the buffers."""
        self._observed.fill(UNKNOWN)
        self._predicted.fill(PRIOR_PROBABILITY)
        self._was_predicted.fill(False)
        self.prediction_count = 0
        self.observed_cells = 0
        self.observed_coverage_cells = 0
        self.predicted_free_coverage_cells = self.coverage_cells if PRIOR_PROBABILITY < self.free_probability_threshold else 0

    def subscribe(self, subscriber: BeliefSubscriber) -> None:
        """Call ``subscriber.on_belief_change`` after every scan or prediction that changes a cell, in subscription order."""
        if not callable(getattr(subscriber, "on_belief_change", None)):
            raise ConfigError(f"a belief subscriber needs an on_belief_change(change) method, got {type(subscriber).__name__}")
        self._subscribers.append(subscriber)

    def _announce(self, window: CellWindow, observed_changed: bool, new_cells: np.ndarray | None = None) -> None:
        change = BeliefChange(window, observed_changed, self, new_cells)
        for subscriber in self._subscribers:
            subscriber.on_belief_change(change)

    @property
    def observed(self) -> np.ndarray:
        """(H, W) uint8 codes FREE / UNKNOWN / OCCUPIED (read-only view)."""
        return self._observed_view

    @property
    def predicted(self) -> np.ndarray:
        """(H, W) float32 occupancy probabilities (read-only view)."""
        return self._predicted_view

    @property
    def was_predicted(self) -> np.ndarray:
        """(H, W) bool, read-only: True where a local prediction was ever fused (on the map, observed or not).

        Unobserved cells where it is False still hold the 0.5 prior: "never predicted" is not
        "predicted uncertain", and planners that threshold ``predicted`` should tell them apart.
        """
        return self._was_predicted_view

    # ------------------------------------------------------------------ scans
    def integrate_scan(self, pose: Pose | Sequence[float], scan: LidarScan) -> BeliefUpdate:
        """Integrate a scan taken at ``pose`` on a grid of this frame (rule in the module docstring).

        Walks every non-dropped beam again along ``scan.directions`` up to its recorded end cell
        (``scan.end_cells_rc``; max range for a beam without a hit), so it needs no ground truth.
        :meth:`cast_and_integrate` does the same update fused with the cast, about twice as fast.
        """
        if not isinstance(scan, LidarScan):
            raise ConfigError(f"integrate_scan needs a LidarScan, got {type(scan).__name__}")
        if scan.frame != self.frame:
            raise ConfigError(f"scan was taken on a grid with frame {scan.frame}, the belief map has {self.frame}")
        pose = Pose(*map(float, pose))
        if pose != scan.pose:
            raise ConfigError(f"integrate_scan pose {pose} differs from the pose the scan was taken at {scan.pose}")
        row0, col0 = self.frame.world_to_cell(pose.x_m, pose.y_m)
        stats = raycast.new_stats()
        max_t = scan.max_range_m / self.resolution_m
        raycast.mark_beams(
            self._observed, self._predicted, self.coverage_mask, row0, col0, scan.directions,
            max_t, scan.hits, scan.end_cells_rc, scan.dropped,
            self.free_probability_threshold, stats, self._new_cells_for(scan.num_beams, max_t),
        )
        return self._commit_stats(stats)

    def cast_and_integrate(self, cast: BeamCast) -> BeliefUpdate:
        """Cast a lidar sweep on its ground-truth blocking mask and mark what its beams cross, in one fused pass.

        Fills ``cast``'s outputs exactly as :meth:`BeamCast.cast` does and updates the belief
        exactly as :meth:`integrate_scan` of the resulting scan would (``Lidar.scan_into`` uses it).
        """
        if not isinstance(cast, BeamCast):
            raise ConfigError(f"cast_and_integrate needs a BeamCast, got {type(cast).__name__}")
        if cast.frame != self.frame:
            raise ConfigError(f"the beams are cast on a grid with frame {cast.frame}, the belief map has {self.frame}")
        stats = raycast.new_stats()
        new_cells = self._new_cells_for(int(cast.offsets_rad.shape[0]), cast.max_range_cells)
        raycast.cast_and_mark_beams(*cast.geometry_arguments(), self._observed, self._predicted, self.coverage_mask,
                                    self.free_probability_threshold, stats, new_cells, *cast.output_arguments())
        return self._commit_stats(stats)

    def _new_cells_for(self, num_beams: int, max_t: float) -> np.ndarray:
        """The new-cells buffer, grown (once) to hold what a scan of ``num_beams`` beams reaching ``max_t`` cells can observe."""
        rows = raycast.new_cells_rows(self.shape[0], self.shape[1], num_beams, max_t)
        if self._new_cells.shape[0] < rows:
            self._new_cells = raycast.new_cells_buffer(rows)
        return self._new_cells

    def _commit_stats(self, stats: np.ndarray) -> BeliefUpdate:
        """Fold a marking kernel's statistics into the counters and describe the update."""
        new_observed = int(stats[raycast.STAT_NEW_OBSERVED])
        if new_observed == 0:
            return BeliefUpdate(EMPTY_WINDOW, 0, 0, 0, 0, 0)
        new_coverage = int(stats[raycast.STAT_NEW_COVERAGE])
        pred_delta = int(stats[raycast.STAT_PRED_FREE_COVERAGE_DELTA])
        self.observed_cells += new_observed
        self.observed_coverage_cells += new_coverage
        self.predicted_free_coverage_cells += pred_delta
        window = CellWindow(int(stats[raycast.STAT_ROW_MIN]), int(stats[raycast.STAT_ROW_MAX]) + 1,
                            int(stats[raycast.STAT_COL_MIN]), int(stats[raycast.STAT_COL_MAX]) + 1)
        new_cells = self._new_cells[:new_observed, 0]
        new_cells.flags.writeable = False
        self._announce(window, observed_changed=True, new_cells=new_cells)
        return BeliefUpdate(window, new_observed, int(stats[raycast.STAT_NEW_FREE]),
                            int(stats[raycast.STAT_NEW_OCCUPIED]), new_coverage, pred_delta)

    # ------------------------------------------------------------------ predictor windows
    def window_bounds(self, centre_rc: tuple[int, int], side_cells: int) -> tuple[CellWindow, CellWindow]:
        """The square window of side ``side_cells`` around ``centre_rc``; see :func:`window_bounds`."""
        return window_bounds(self.shape, centre_rc, side_cells)

    def local_window(self, centre_rc: tuple[int, int], side_cells: int = 256) -> np.ndarray:
        """Predictor input (paper encoding): float32 (3, S, S) binary channels free / uncertain / obstacle
        of the observed map around ``centre_rc`` (see :func:`window_bounds`); off-map cells are uncertain."""
        out = np.empty((3, _as_side(side_cells), _as_side(side_cells)), dtype=np.float32)
        return self.local_window_into(centre_rc, out)

    def local_window_into(self, centre_rc: tuple[int, int], out: np.ndarray) -> np.ndarray:
        """:meth:`local_window` written into a preallocated float32 (3, S, S) buffer; returns ``out``."""
        return encode_window_into(self._observed, centre_rc, out)

    def predicted_window(self, centre_rc: tuple[int, int], side_cells: int = 256, out: np.ndarray | None = None) -> np.ndarray:
        """float32 (S, S) copy of ``predicted`` around ``centre_rc`` (same window as :meth:`local_window`);
        off-map cells hold the prior 0.5. Writes into ``out`` when given."""
        s = _as_side(side_cells)
        if out is None:
            out = np.empty((s, s), dtype=np.float32)
        elif not (isinstance(out, np.ndarray) and out.dtype == np.float32 and out.shape == (s, s)):
            raise ConfigError(f"predicted window buffer must be a float32 ({s}, {s}) array, got "
                              f"{getattr(out, 'dtype', type(out).__name__)} {getattr(out, 'shape', '')}")
        on_map, in_window = self.window_bounds(centre_rc, s)
        out.fill(PRIOR_PROBABILITY)
        if not on_map.is_empty:
            out[in_window.slices] = self._predicted[on_map.slices]
        return out

    def predicted_window_bytes(self, centre_rc: tuple[int, int], out: np.ndarray) -> np.ndarray:
        """:meth:`predicted_window` as image bytes (``PROBABILITY_BYTE_SCALE``) in one pass, into the uint8 (S, S) ``out``."""
        if not (isinstance(out, np.ndarray) and out.dtype == np.uint8 and out.ndim == 2 and out.shape[0] == out.shape[1] >= 1):
            raise ConfigError(f"predicted window buffer must be a uint8 (S, S) array, got "
                              f"{getattr(out, 'dtype', type(out).__name__)} {getattr(out, 'shape', '')}")
        r, c = _as_cell(centre_rc)
        s = out.shape[0]
        prior_byte = round(float(PROBABILITY_BYTE_SCALE * np.float32(PRIOR_PROBABILITY)))
        _probability_bytes_window(self._predicted, r - s // 2, c - s // 2, out, np.uint8(prior_byte))
        return out

    def fuse_prediction(self, centre_rc: tuple[int, int], probabilities: np.ndarray) -> CellWindow:
        """Write a local (S, S) float32 occupancy prediction centred on ``centre_rc`` into ``predicted``
        with :func:`fuse_newest_prediction` and announce it; returns the on-map window written (observed cells unchanged)."""
        probabilities = _check_probabilities(probabilities)
        on_map, in_window = self.window_bounds(centre_rc, probabilities.shape[0])
        if on_map.is_empty:
            return EMPTY_WINDOW
        target = self._predicted[on_map.slices]
        coverage = self.coverage_mask[on_map.slices]
        thr = self.free_probability_threshold
        before = int(np.count_nonzero((target < thr) & coverage))
        fuse_newest_prediction(target, self._observed[on_map.slices], probabilities[in_window.slices])
        self._was_predicted[on_map.slices] = True
        self.prediction_count += 1
        self.predicted_free_coverage_cells += int(np.count_nonzero((target < thr) & coverage)) - before
        self._announce(on_map, observed_changed=False)
        return on_map


def _as_cell(centre_rc: tuple[int, int]) -> tuple[int, int]:
    try:
        r, c = centre_rc
        if isinstance(r, (bool, np.bool_)) or isinstance(c, (bool, np.bool_)) or int(r) != r or int(c) != c:
            raise ValueError
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"centre_rc must be an integer (row, col) cell, got {centre_rc!r}") from exc
    return int(r), int(c)


def _as_side(side_cells: int) -> int:
    if isinstance(side_cells, bool) or not isinstance(side_cells, (int, np.integer)) or side_cells < 1:
        raise ConfigError(f"side_cells must be an integer >= 1, got {side_cells!r}")
    return int(side_cells)


def _check_probabilities(probabilities: np.ndarray) -> np.ndarray:
    """Validate a predictor's local output: a square float32 (S, S) array of finite values in [0, 1]."""
    if not isinstance(probabilities, np.ndarray):
        raise PredictorError(f"prediction must be a numpy array, got {type(probabilities).__name__}")
    if probabilities.dtype != np.float32:
        raise PredictorError(f"prediction must be float32, got {probabilities.dtype}")
    if probabilities.ndim != 2 or probabilities.shape[0] != probabilities.shape[1] or probabilities.shape[0] < 1:
        raise PredictorError(f"prediction must be a square (S, S) array, got shape {probabilities.shape}")
    lo, hi = float(probabilities.min()), float(probabilities.max())
    if not (math.isfinite(lo) and math.isfinite(hi) and lo >= 0.0 and hi <= 1.0):
        raise PredictorError(f"prediction values must be finite probabilities in [0, 1], got range [{lo}, {hi}]")
    return probabilities


def window_bounds(shape: tuple[int, int], centre_rc: tuple[int, int], side_cells: int) -> tuple[CellWindow, CellWindow]:
    """The square window of side ``side_cells`` whose cell ``(S//2, S//2)`` is ``centre_rc``, on a map of ``shape``.

    Returns ``(on_map, in_window)``: the on-map part in map cells and the same part in
    window coordinates (both empty when the window lies entirely off the map).
    """
    r, c = _as_cell(centre_rc)
    s = _as_side(side_cells)
    top, left = r - s // 2, c - s // 2
    h, w = shape
    r0, r1 = max(top, 0), min(top + s, h)
    c0, c1 = max(left, 0), min(left + s, w)
    if r0 >= r1 or c0 >= c1:
        return EMPTY_WINDOW, EMPTY_WINDOW
    return CellWindow(r0, r1, c0, c1), CellWindow(r0 - top, r1 - top, c0 - left, c1 - left)


def encode_window_into(observed: np.ndarray, centre_rc: tuple[int, int], out: np.ndarray) -> np.ndarray:
    """The one predictor-input encoder: one-hot free / uncertain / obstacle channels of the (S, S) window of
    ``observed`` (uint8 codes) around ``centre_rc``, written into ``out`` (3, S, S); off-map cells are uncertain.

    ``out`` is float32 (channels 0.0 / 1.0, the predictor input) or uint8 (0 / 255, the env's image observation).
    """
    if not (isinstance(out, np.ndarray) and out.dtype in (np.float32, np.uint8) and out.ndim == 3
            and out.shape[0] == 3 and out.shape[1] == out.shape[2] and out.shape[1] >= 1):
        raise ConfigError(f"local window buffer must be a float32 or uint8 (3, S, S) array, got "
                          f"{getattr(out, 'dtype', type(out).__name__)} {getattr(out, 'shape', '')}")
    r, c = _as_cell(centre_rc)
    s = out.shape[1]
    _encode_window(observed, r - s // 2, c - s // 2, out, out.dtype.type(255 if out.dtype == np.uint8 else 1))
    return out


@numba.njit(cache=True, nogil=True)
def _encode_window(observed, top, left, out, on):
    """One pass of :func:`encode_window_into`: channel k of each window cell is ``on`` where its code is k
    (FREE=0, UNKNOWN=1, OCCUPIED=2, the channel order), off-map cells uncertain. The inner loops run over
    contiguous row slices so that they vectorise."""
    h, w = observed.shape
    s = out.shape[1]
    zero = on - on
    c0 = min(max(-left, 0), s)  # window columns [c0, c1) lie on the map
    c1 = max(min(w - left, s), c0)
    for i in range(s):
        r = top + i
        if r < 0 or r >= h:
            c_off0, c_off1 = s, s  # the whole row is off the map
        else:
            c_off0, c_off1 = c0, c1
            row = observed[r, left + c0:left + c1]
            for code in range(3):
                dst = out[code, i, c0:c1]
                for j in range(row.shape[0]):
                    dst[j] = on if row[j] == code else zero
        out[0, i, :c_off0] = zero
        out[1, i, :c_off0] = on
        out[2, i, :c_off0] = zero
        out[0, i, c_off1:] = zero
        out[1, i, c_off1:] = on
        out[2, i, c_off1:] = zero


@numba.njit(cache=True, nogil=True)
def _probability_bytes_window(predicted, top, left, out, prior_byte):  # pragma: no cover - compiled
    """One pass of :meth:`BeliefMap.predicted_window_bytes`: the (S, S) window at (top, left) of the float32
    ``predicted`` as bytes ``rint(PROBABILITY_BYTE_SCALE * p)`` (float32, half to even), off-map cells ``prior_byte``."""
    h, w = predicted.shape
    s = out.shape[0]
    c0 = min(max(-left, 0), s)  # window columns [c0, c1) lie on the map
    c1 = max(min(w - left, s), c0)
    for i in range(s):
        r = top + i
        if r < 0 or r >= h:
            out[i, :] = prior_byte
            continue
        out[i, :c0] = prior_byte
        out[i, c1:] = prior_byte
        row = predicted[r, left + c0:left + c1]
        dst = out[i, c0:c1]
        for j in range(row.shape[0]):
            dst[j] = np.uint8(np.rint(PROBABILITY_BYTE_SCALE * row[j]))
