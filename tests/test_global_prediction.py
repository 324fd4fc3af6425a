"""The whole-map prediction service: caching by age / shape / step, the tile cache, exact statistics, MC dropout, the PlannerView path."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
import torch

from senseexpo_gym.core.belief import BeliefMap
from senseexpo_gym.core.grid import FREE, OCCUPIED, UNKNOWN, components_containing
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.loaders.kth_grid import load_kth_grid
from senseexpo_gym.policies import MapExConfig, MapExPolicy, make_policy
from senseexpo_gym.policies.mapex import GlobalPrediction as ReExportedPrediction
from senseexpo_gym.policies.mapex import resolve_uncertainty as reexported_resolve
from senseexpo_gym.predictors.base import Predictor
from senseexpo_gym.predictors.global_prediction import GlobalPrediction, GlobalPredictionService, resolve_uncertainty
from senseexpo_gym.predictors.heuristic import SmoothingPredictor, UniformPredictor
from senseexpo_gym.sensors.lidar import Lidar, LidarConfig
from scenes import ConstantPredictor, info_for, planner_view

KTH_FLOOR = "50052750"  # 326 x 428 cells at 0.1 m
TILE = 128


class DropoutNetPredictor(Predictor):
    """A tiny torch model with dropout, run in eval mode by predict() (as a real wrapper does)."""

    name = "dropout-net"

    def __init__(self):
        generator = torch.Generator().manual_seed(0)
        self.model = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3, padding=1), torch.nn.Dropout(0.5), torch.nn.Conv2d(4, 1, 1)).eval()
        with torch.no_grad():
            for parameter in self.model.parameters():
                parameter.copy_(torch.randn(parameter.shape, generator=generator) * 0.5)

    def predict(self, windows):
        self.model.eval()
        with torch.no_grad():
            return torch.sigmoid(self.model(torch.from_numpy(windows)))[:, 0].numpy()


@pytest.fixture(scope="module")
def kth_beliefs(data_root):
    """(grid, belief, observed after the first scans, observed after a few more scans near the start) on a real KTH floor."""
    grid = load_kth_grid(data_root / "kth" / "grids" / KTH_FLOOR, 0.1)
    belief = BeliefMap.for_grid(grid)
    lidar = Lidar(LidarConfig(max_range_m=8.0), grid)
    rng = np.random.default_rng(0)
    start = grid.start_poses[0]
    lidar.scan_into(belief, start, rng)
    first = belief.observed.copy()
    start_rc = np.array(grid.cell_of(start.x_m, start.y_m))
    reachable = np.argwhere(components_containing(grid.free_mask, [tuple(start_rc)]))
    near = reachable[np.hypot(*(reachable - start_rc).T) < 40]
    for r, c in near[rng.choice(len(near), 3)]:
        lidar.scan_into(belief, grid.cell_to_world(r + 0.5, c + 0.5) + (0.0,), rng)
    return grid, belief, first, belief.observed.copy()


def tile_count(shape, side=TILE):
    return -(-shape[0] // side) * -(-shape[1] // side)


# ---------------------------------------------------------------------- caching
def test_get_refreshes_by_age_for_a_new_shape_and_when_the_step_goes_back(kth_beliefs):
    _, _, first, later = kth_beliefs
    service = GlobalPredictionService([SmoothingPredictor(), UniformPredictor()], window_cells=TILE, refresh_every_steps=5)
    assert service.prediction is None and service.method == "ensemble"
    a = service.get(first, 0)
    assert a.step == 0 and a.tiles_predicted == tile_count(first.shape) and service.prediction is a
    assert service.get(later, 4) is a  # 4 steps old: still fresh, although the map changed
    b = service.get(later, 5)  # 5 steps old: refreshed, from the tile cache
    assert b is not a and b.step == 5 and 0 < b.tiles_predicted < tile_count(first.shape)
    assert service.get(later, 9) is b
    c = service.get(later, 3)  # the step went back (a new episode without reset): refreshed
    assert c is not b and c.step == 3 and c.tiles_predicted == 0  # nothing changed since b: no tile re-predicted
    np.testing.assert_array_equal(c.mean, b.mean)
    cropped = np.ascontiguousarray(later[:200, :300])
    d = service.get(cropped, 4)  # another map shape: refreshed, every tile (the cache is for the old shape)
    assert d.mean.shape == cropped.shape and d.tiles_predicted == tile_count(cropped.shape)
    e = service.refresh(cropped, 4)  # refresh always recomputes; the tile cache is honoured
    assert e is not d and e.tiles_predicted == 0 and service.get(cropped, 5) is e
    assert service.tiles_predicted_total == a.tiles_predicted + b.tiles_predicted + d.tiles_predicted
    service.reset(0)
    assert service.prediction is None and service.get(later, 9).tiles_predicted == tile_count(later.shape)


def test_the_tile_cache_gives_exactly_a_full_refresh(kth_beliefs):
    _, _, first, later = kth_beliefs
    members = [SmoothingPredictor(), ConstantPredictor(0.3)]
    cached = GlobalPredictionService(members, window_cells=TILE)
    before = cached.refresh(first, 0)
    before_mean = before.mean.copy()
    after = cached.refresh(later, 10)
    full = GlobalPredictionService(members, window_cells=TILE, cache_tiles=False).refresh(later, 10)
    assert 0 < after.tiles_predicted < full.tiles_predicted == tile_count(later.shape)
    np.testing.assert_array_equal(after.mean, full.mean)
    np.testing.assert_array_equal(after.variance, full.variance)
    np.testing.assert_array_equal(before.mean, before_mean)  # the earlier prediction was left as it was
    assert not np.array_equal(before.mean, after.mean)


# ---------------------------------------------------------------------- statistics
def member_maps(members, belief, observed_shape, side=TILE):
    """(K, H, W) whole-map member predictions built independently: each tile encoded by the env's own window encoder."""
    h, w = observed_shape
    out = np.empty((len(members), h, w), np.float32)
    for r0 in range(0, h, side):
        for c0 in range(0, w, side):
            window = belief.local_window((r0 + side // 2, c0 + side // 2), side)[None]
            for k, member in enumerate(members):
                out[k, r0 : r0 + side, c0 : c0 + side] = member(window)[0][: min(side, h - r0), : min(side, w - c0)]
    return out


def test_ensemble_mean_and_variance_are_numpy_over_the_members_and_observed_cells_are_certain(kth_beliefs):
    _, belief, _, later = kth_beliefs
    members = [SmoothingPredictor(), SmoothingPredictor(sigma_cells=5.0, gain=0.9), ConstantPredictor(0.7)]
    prediction = GlobalPredictionService(members, window_cells=TILE).refresh(later, 7)
    stack = member_maps(members, belief, later.shape).astype(np.float64)
    unknown = later == UNKNOWN
    assert prediction.method == "ensemble" and prediction.step == 7
    assert prediction.mean.dtype == np.float32 and prediction.variance.dtype == np.float32
    np.testing.assert_array_equal(prediction.mean[unknown], stack.mean(axis=0).astype(np.float32)[unknown])
    np.testing.assert_array_equal(prediction.variance[unknown], stack.var(axis=0).astype(np.float32)[unknown])
    assert prediction.variance[unknown].max() > 0.01
    assert (prediction.mean[later == FREE] == 0).all() and (prediction.mean[later == OCCUPIED] == 1).all()
    assert (prediction.variance[~unknown] == 0).all()
    # One deterministic predictor: its prediction and the Bernoulli variance p (1 - p).
    single = GlobalPredictionService(SmoothingPredictor(), window_cells=TILE).refresh(later, 0)
    p = stack[0]
    assert single.method == "bernoulli"
    np.testing.assert_array_equal(single.mean[unknown], p.astype(np.float32)[unknown])
    np.testing.assert_array_equal(single.variance[unknown], (p * (1 - p)).astype(np.float32)[unknown])


def test_mc_dropout_is_reproducible_from_the_seed_and_leaves_the_process_torch_stream_alone():
    observed = np.full((64, 96), UNKNOWN, np.uint8)
    observed[20:44, 20:70] = FREE
    observed[19, 20:70] = OCCUPIED
    predictor = DropoutNetPredictor()
    service = GlobalPredictionService(predictor, window_cells=32, mc_dropout_samples=4, cache_tiles=False)
    assert service.method == "mc_dropout"

    def two_refreshes(seed):
        service.reset(seed)
        return service.refresh(observed, 0), service.refresh(observed, 10)

    torch.manual_seed(123)
    first, second = two_refreshes(5)
    after = torch.rand(2)
    torch.manual_seed(999)  # whatever the process drew before: the same seed gives the same samples
    again_first, again_second = two_refreshes(5)
    for a, b in ((first, again_first), (second, again_second)):
        np.testing.assert_array_equal(a.mean, b.mean)
        np.testing.assert_array_equal(a.variance, b.variance)
    assert first.variance[observed == UNKNOWN].max() > 1e-4
    assert not np.array_equal(first.variance, second.variance)  # the next draw has masks of its own
    assert not np.array_equal(two_refreshes(6)[0].variance, first.variance)  # another episode seed
    torch.manual_seed(123)
    assert torch.equal(torch.rand(2), after)  # the refreshes drew nothing from the process's torch stream
    assert not any(m.training for m in predictor.model.modules())  # dropout is off again afterwards


# ---------------------------------------------------------------------- config
@pytest.mark.parametrize("field, kwargs", [
    ("window_cells", {"window_cells": 0}),
    ("window_cells", {"window_cells": 12.5}),
    ("refresh_every_steps", {"refresh_every_steps": 0}),
    ("refresh_every_steps", {"refresh_every_steps": True}),
    ("mc_dropout_samples", {"mc_dropout_samples": 1}),
    ("cache_tiles", {"cache_tiles": 1}),
    ("uncertainty", {"uncertainty": "gaussian"}),
])
def test_bad_service_config_raises_a_config_error_naming_the_field(field, kwargs):
    with pytest.raises(ConfigError, match=f"GlobalPredictionService.{field}"):
        GlobalPredictionService(UniformPredictor(), **kwargs)


def test_bad_predictors_and_impossible_methods_raise():
    for bad in ([], "smoothing", [UniformPredictor(), "smoothing"], None):
        with pytest.raises(ConfigError, match="GlobalPredictionService.predictors"):
            GlobalPredictionService(bad)
    with pytest.raises(ConfigError, match="at least two"):
        GlobalPredictionService(UniformPredictor(), uncertainty="ensemble")
    with pytest.raises(ConfigError, match="single predictor"):
        GlobalPredictionService([UniformPredictor(), UniformPredictor()], uncertainty="mc_dropout")
    with pytest.raises(ConfigError, match="use_env_global_prediction"):
        MapExConfig(use_env_global_prediction="yes")
    with pytest.raises(ConfigError, match="needs one Predictor"):
        MapExPolicy([], MapExConfig())
    # The mapex module re-exports the moved names.
    assert ReExportedPrediction is GlobalPrediction and reexported_resolve is resolve_uncertainty


# ---------------------------------------------------------------------- the PlannerView path
def hall_scene():
    """A walled hall open to unknown space at its left (col 24) and right (col 55) ends; the robot nearer the right."""
    observed = np.full((40, 80), UNKNOWN, np.uint8)
    observed[4:36, 24:56] = OCCUPIED
    observed[5:35, 25:55] = FREE
    observed[5:35, 24] = observed[5:35, 55] = UNKNOWN
    return planner_view(observed, robot_rc=(20, 45), sensor_range_m=2.5, step=3)


def left_uncertain_prediction(view):
    observed = view.observed
    mean = np.where(observed == FREE, 0.0, np.where(observed == OCCUPIED, 1.0, 0.5)).astype(np.float32)
    variance = np.zeros(observed.shape, np.float32)
    variance[:, 5:20] = 0.25  # only the space left of the left end is uncertain
    variance[observed != UNKNOWN] = 0.0
    return GlobalPrediction(mean, variance, view.step, "ensemble", 0)


def test_mapex_reads_the_planner_view_prediction_only_when_configured():
    base = hall_scene()
    calls = []

    def shared():
        calls.append(1)
        return left_uncertain_prediction(base)

    view = dataclasses.replace(base, global_prediction=shared)
    own = MapExPolicy(ConstantPredictor(0.5), MapExConfig(window_cells=64))  # default: its own service, even-handed variance
    own.act(None, info_for(view))
    assert own.goal.cell_rc[1] == 54 and not calls and own.prediction.method == "bernoulli"  # the nearer end
    uses_env = MapExPolicy(ConstantPredictor(0.5), MapExConfig(window_cells=64, use_env_global_prediction=True))
    uses_env.act(None, info_for(view))
    assert uses_env.goal.cell_rc[1] == 25 and len(calls) == 1 and uses_env.tiles_predicted_total == 0  # the uncertain end
    assert uses_env.prediction.method == "ensemble"
    uses_env.reset(0)
    uses_env.act(None, info_for(base))  # a view without a shared prediction: the policy's own service
    assert uses_env.goal.cell_rc[1] == 54 and uses_env.tiles_predicted_total == 2 and len(calls) == 1
    # Built without predictors: the view's prediction or a clear error.
    env_only = make_policy("mapex", use_env_global_prediction=True)
    assert env_only.prediction_service is None and env_only.uncertainty_method is None
    env_only.act(None, info_for(view))
    assert env_only.goal.cell_rc[1] == 25 and len(calls) == 2
    env_only.reset(0)
    with pytest.raises(ConfigError, match="global_prediction"):
        env_only.act(None, info_for(base))
    cropped = planner_view(base.observed[:20], robot_rc=(10, 45), sensor_range_m=2.5, step=3)
    wrong = dataclasses.replace(base, global_prediction=lambda: left_uncertain_prediction(cropped))  # not this map's shape
    with pytest.raises(ConfigError, match="shape"):
        env_only.act(None, info_for(wrong))


def test_a_shared_service_wired_as_the_env_does_gives_the_policy_s_own_goal_and_prediction(kth_beliefs):
    grid, _, _, later = kth_beliefs
    members = [SmoothingPredictor(), UniformPredictor()]
    start = grid.start_poses[0]
    robot_rc = grid.cell_of(start.x_m, start.y_m)
    view = planner_view(later, robot_rc=robot_rc, sensor_range_m=8.0, step=12)
    service = GlobalPredictionService(members, window_cells=TILE, refresh_every_steps=10)
    shared_view = dataclasses.replace(view, global_prediction=functools.partial(service.get, view.observed, view.step))
    own = MapExPolicy(members, MapExConfig(window_cells=TILE))
    shared = make_policy("mapex", use_env_global_prediction=True)
    own.act(None, info_for(view))
    shared.act(None, info_for(shared_view))
    assert own.goal is not None and shared.goal.cell_rc == own.goal.cell_rc and shared.goal.score == own.goal.score
    np.testing.assert_array_equal(shared.prediction.mean, own.prediction.mean)
    np.testing.assert_array_equal(shared.prediction.variance, own.prediction.variance)
    assert service.tiles_predicted_total == own.tiles_predicted_total == tile_count(later.shape)


def test_the_env_shares_its_prediction_lazily_and_mapex_can_plan_on_it(data_root, monkeypatch):
    """The env offers one whole-map prediction of its own predictor per step: computed only when asked, cached by age,
    equal to a service of its own over the same belief, dropped when a view is pickled; none with the oracle."""
    import pickle

    import gymnasium as gym

    monkeypatch.setenv("SENSEEXPO_DATA", str(data_root))
    env = gym.make("SenseExpo-KTH-v0", predictor="smoothing", window_cells=64, overview_cells=64,
                   global_prediction_refresh_steps=10, map_source="file", map_path=str(data_root / "kth" / "grids" / KTH_FLOOR))
    _, info = env.reset(seed=0, options={"start_index": 0})
    for _ in range(3):  # nobody asks: nothing is predicted
        _, _, _, _, info = env.step(info["planner_view"].action_for_cell(*info["planner_view"].robot_cell))
    view = info["planner_view"]
    first = view.global_prediction()
    expected = GlobalPredictionService(SmoothingPredictor(), window_cells=64).refresh(view.observed, view.step)
    np.testing.assert_array_equal(first.mean, expected.mean)
    assert first.step == view.step == 3 and first.tiles_predicted == tile_count(view.shape, 64)
    assert info["planner_view"].global_prediction() is first  # the same step again: cached
    policy = make_policy("mapex", use_env_global_prediction=True, window_cells=64)
    policy.act(None, info)
    assert policy.prediction is first and policy.goal is not None
    assert pickle.loads(pickle.dumps(view)).global_prediction is None
    oracle = gym.make("SenseExpo-KTH-v0", predictor="oracle", window_cells=64, overview_cells=64)
    assert oracle.reset(seed=0)[1]["planner_view"].global_prediction is None
    env.close()
    oracle.close()


def test_mc_dropout_of_the_shipped_senseexpo_net_samples_its_torch_module_not_the_onnx_graph(data_root):
    """The shipped SenseExpoNet-S runs through ONNX Runtime, whose graph has no dropout: MC dropout must still sample masks."""
    from senseexpo_gym.predictors.pretrained import pretrained_checkpoint_path
    from senseexpo_gym.predictors.registry import make_predictor
    from senseexpo_gym.predictors.torch_predictor import TorchPredictor

    grid = load_kth_grid(data_root / "kth" / "grids" / "50052750")
    belief = BeliefMap.for_grid(grid)
    Lidar(LidarConfig(), grid).scan_into(belief, grid.start_poses[0], np.random.default_rng(0))
    fast = make_predictor("senseexpo-s")
    eager = TorchPredictor.from_checkpoint(pretrained_checkpoint_path("senseexpo-s"), runtime="torch")
    assert (fast.runtime, eager.runtime) == ("onnxruntime", "torch")
    results = []
    for predictor in (fast, eager):
        service = GlobalPredictionService(predictor, window_cells=256, mc_dropout_samples=3)
        assert service.method == "mc_dropout"
        service.reset(7)
        results.append(service.refresh(belief.observed, 0))
    unknown = belief.observed == UNKNOWN
    assert results[0].variance[unknown].max() > 1e-3  # the passes differ: the masks were sampled
    np.testing.assert_array_equal(results[0].variance, results[1].variance)  # exactly the torch runtime's passes
    np.testing.assert_array_equal(results[0].mean, results[1].mean)
    window = np.zeros((1, 3, 256, 256), np.float32)
    window[:, 1] = 1.0
    assert not np.array_equal(fast(window), eager(window))  # outside MC dropout the graph runs again
