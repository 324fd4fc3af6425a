"""The calibrated shipped predictors: the fitted sigmoid temperatures and the loader the registry uses.

Temperature scaling (Guo et al. 2017, for a sigmoid output): the networks' ``forward`` returns
logits ``z`` and :class:`~senseexpo_gym.predictors.torch_predictor.TorchPredictor` returns
``sigmoid(z / T)``. The temperatures of :data:`SHIPPED_TEMPERATURES` were fitted offline on
``kth-val-1024``, the seed-3 KTH *training-floor* validation set (its first 256 windows are the
model card's ``kth-val``); the names ``"senseexpo-s-calibrated"``, ``"unet-s-calibrated"``,
``"lama-s-calibrated"`` load the shipped checkpoints with them (:func:`load_calibrated`).
Fitting them, and scoring calibration (reliability diagrams, ECE), is research tooling:
:mod:`senseexpo_gym.research.calibration` and ``senseexpo-calibrate``.
"""

from __future__ import annotations

from senseexpo_gym.errors import PredictorError
from senseexpo_gym.predictors.base import Predictor

#: Temperatures fitted by ``senseexpo-calibrate`` (:func:`senseexpo_gym.research.calibration.fit_predictor_temperature`)
#: on the unobserved cells of ``kth-val-1024`` (``senseexpo-dataset --split train --samples 1024 --seed 3``:
#: KTH XML training floors, never the test floors) for the shipped checkpoints.
#: Fitted values 3.78164, 2.81899, 15.6075 (logit-space NLL 1.0019 -> 0.4568, 0.7655 -> 0.4575,
#: 4.0595 -> 0.4702 nats over 55.1M cells), rounded to 4 significant digits.
SHIPPED_TEMPERATURES: dict[str, float] = {
    "senseexpo-s": 3.782,
    "unet-s": 2.819,
    "lama-s": 15.61,
}
#: Where the shipped temperatures come from (stored with the calibrated predictors' metadata).
SHIPPED_TEMPERATURES_SOURCE = "kth-val-1024 (senseexpo-dataset --split train --samples 1024 --seed 3), unobserved cells, NLL"
#: Registered name of a calibrated shipped model -> the shipped model it calibrates.
CALIBRATED_SUFFIX = "-calibrated"


def shipped_temperature(name: str) -> float:
    """The temperature fitted for the shipped checkpoint ``name`` (``"senseexpo-s"``, ``"unet-s"``, ``"lama-s"``)."""
    if name not in SHIPPED_TEMPERATURES:
        raise PredictorError(f"no fitted temperature for {name!r}; calibrated: {sorted(SHIPPED_TEMPERATURES)}")
    return SHIPPED_TEMPERATURES[name]


def calibrated_names() -> list[str]:
    """The registered names of the calibrated shipped models (``"<name>-calibrated"``)."""
    return [name + CALIBRATED_SUFFIX for name in SHIPPED_TEMPERATURES]


def load_calibrated(name: str, device: str = "cpu") -> Predictor:
    """The shipped predictor ``name`` (or ``"<name>-calibrated"``) with its fitted temperature, named ``"<name>-calibrated"``."""
    from senseexpo_gym.predictors.pretrained import PRETRAINED, pretrained_checkpoint_path
    from senseexpo_gym.predictors.torch_predictor import TorchPredictor

    base = name[: -len(CALIBRATED_SUFFIX)] if name.endswith(CALIBRATED_SUFFIX) else name
    temperature = shipped_temperature(base)
    _, arch = PRETRAINED[base]
    return TorchPredictor.from_checkpoint(pretrained_checkpoint_path(base), device=device, name=base + CALIBRATED_SUFFIX,
                                          expected_arch=arch, temperature=temperature)
