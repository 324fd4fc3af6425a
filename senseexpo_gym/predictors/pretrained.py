"""The shipped predictor checkpoints, registered by name: ``"senseexpo-s"`` (SenseExpoNet-S), ``"unet-s"`` (U-Net-S), ``"lama-s"`` (LaMa-S),
and ``"lama-s-subset-0/1/2"`` (the LaMa-S ensemble members of the MapEx-style baseline, ``"lama-s-ensemble"``).

The files live in the package (``senseexpo_gym/predictors/weights/``, see ``MODEL_CARD.md``
there) and are found with :mod:`importlib.resources`, so they work offline on a fresh install.
The checkpoints of :data:`ONNX_GRAPHS` come with their ONNX logits graph, which the predictor
runs with ONNX Runtime when it is installed (the ``onnx`` extra; see
:mod:`senseexpo_gym.predictors.torch_predictor`).
Importing this module registers the names with
:func:`~senseexpo_gym.predictors.registry.register_predictor`; torch is imported only when a
predictor is built.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from senseexpo_gym.errors import PredictorError
from senseexpo_gym.predictors.base import Predictor
from senseexpo_gym.predictors.registry import register_predictor

WEIGHTS_PACKAGE = "senseexpo_gym.predictors"
WEIGHTS_FOLDER = "weights"

#: Registered name -> (checkpoint file in the weights folder, architecture it must hold).
PRETRAINED: dict[str, tuple[str, str]] = {
    "senseexpo-s": ("senseexpo_s.pt", "senseexpo_net"),
    # SenseExpoNet-S fine-tuned 250 steps with a BCE term added to the paper's loss (model card): it plans better.
    "senseexpo-s-bce": ("senseexpo_s_bce.pt", "senseexpo_net"),
    "unet-s": ("unet_s.pt", "unet"),
    "lama-s": ("lama_s.pt", "lama"),
    # MapEx-style ensemble members: LaMa-S trained on disjoint thirds of the KTH XML training floors (model card).
    "lama-s-subset-0": ("lama_s_subset_0.pt", "lama"),
    "lama-s-subset-1": ("lama_s_subset_1.pt", "lama"),
    "lama-s-subset-2": ("lama_s_subset_2.pt", "lama"),
}
#: Shipped checkpoints with their ONNX logits graph beside them (``name.onnx``): those ONNX Runtime runs faster than torch
#: on the CPU (``benchmarks/bench_predictor_latency.py``: SenseExpoNet-S 31 vs 46 ms on one thread; LaMa-S is slower, 80 vs 55 ms).
ONNX_GRAPHS = ("senseexpo-s", "senseexpo-s-bce")
#: Shipped ensembles by name: ``senseexpo-bench --mapex-predictor lama-s-ensemble`` expands to its members.
ENSEMBLES: dict[str, tuple[str, ...]] = {"lama-s-ensemble": ("lama-s-subset-0", "lama-s-subset-1", "lama-s-subset-2")}


def pretrained_checkpoint_path(name: str) -> Path:
    """Filesystem path of the shipped checkpoint registered as ``name``; a clear error when it is not installed."""
    if name not in PRETRAINED:
        raise PredictorError(f"no shipped checkpoint named {name!r}; shipped: {sorted(PRETRAINED)}")
    filename, _ = PRETRAINED[name]
    resource = resources.files(WEIGHTS_PACKAGE).joinpath(WEIGHTS_FOLDER, filename)
    if not resource.is_file():
        raise PredictorError(f"shipped checkpoint {filename!r} for predictor {name!r} is missing from the installed package ({resource})")
    return Path(str(resource))


def load_pretrained(name: str, device: str = "cpu") -> Predictor:
    """The shipped predictor ``name`` as a :class:`~senseexpo_gym.predictors.torch_predictor.TorchPredictor`."""
    from senseexpo_gym.predictors.torch_predictor import TorchPredictor

    _, arch = PRETRAINED.get(name, (None, None))
    return TorchPredictor.from_checkpoint(pretrained_checkpoint_path(name), device=device, name=name, expected_arch=arch)


def export_shipped_graphs() -> list[Path]:
    """Re-export the ONNX logits graphs of :data:`ONNX_GRAPHS` (needed after retraining one of them; the ``onnx`` extra)."""
    from senseexpo_gym.predictors.torch_predictor import export_checkpoint_onnx

    return [export_checkpoint_onnx(pretrained_checkpoint_path(name)) for name in ONNX_GRAPHS]


def _register_all() -> None:
    for registered_name in PRETRAINED:
        register_predictor(registered_name, lambda n=registered_name: load_pretrained(n))


_register_all()
