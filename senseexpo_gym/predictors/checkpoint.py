"""One-file network checkpoints: architecture name, config, weights and metadata, saved atomically.

The file is a ``torch.save`` of a plain dict (str, numbers, bools, lists, dicts, tensors), so
it loads with ``torch.load(weights_only=True)`` -- no pickled classes, no code execution::

    {"format": "senseexpo_gym.checkpoint", "format_version": 1,
     "arch": "senseexpo_net", "config": {...}, "state_dict": {...},
     "extra": {"recipe": {...}, "metrics": {...}, "resnet_pl": True, ...}}

An optional ``extra["temperature"]`` (a float > 0) is the sigmoid temperature a
:class:`~senseexpo_gym.predictors.torch_predictor.TorchPredictor` built from the file applies
to the logits (``sigmoid(logits / T)``; absent = 1, the network's own probabilities); see
:func:`checkpoint_temperature`, :mod:`senseexpo_gym.predictors.calibrated` and
:mod:`senseexpo_gym.research.calibration` (which fits it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import torch

from senseexpo_gym.atomic import atomic_write
from senseexpo_gym.errors import ConfigError, MapNotFoundError, PredictorError
from senseexpo_gym.predictors.nets import ARCHITECTURES, ConfiguredNet, build_network
from senseexpo_gym.predictors.nets.blocks import UNetBackbone

CHECKPOINT_FORMAT = "senseexpo_gym.checkpoint"
CHECKPOINT_FORMAT_VERSION = 1
_REQUIRED_KEYS = ("format", "format_version", "arch", "config", "state_dict", "extra")


def save_checkpoint(path: str | Path, model: ConfiguredNet, config: Any = None, extra: Mapping[str, Any] | None = None) -> Path:
    """Write ``model`` (its architecture, config and weights) plus ``extra`` metadata to ONE file, atomically.

    ``config`` defaults to ``model.config`` and must equal it (it is what rebuilds the model);
    ``extra`` holds plain values only (training recipe, metrics, whether ResNetPL was used...).
    The file is written to a temporary file in the same folder, then moved over ``path``.
    """
    path = Path(path)
    if not isinstance(model, ConfiguredNet) or model.arch_name not in ARCHITECTURES:
        raise PredictorError(f"cannot checkpoint {type(model).__name__} to {path}: not one of the registered networks {sorted(ARCHITECTURES)}")
    config = model.config if config is None else config
    if config != model.config:
        raise PredictorError(f"cannot checkpoint to {path}: the given config {config!r} is not the model's config {model.config!r}")
    extra = dict(extra or {})
    _check_plain(extra, "extra")
    payload = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "arch": model.arch_name,
        "config": config.to_dict(),
        "state_dict": {name: tensor.detach().cpu().clone() for name, tensor in model.state_dict().items()},
        "extra": extra,
    }
    if not path.parent.is_dir():
        raise MapNotFoundError(f"cannot write checkpoint {path}: folder {path.parent} does not exist")
    return atomic_write(path, lambda stream: torch.save(payload, stream))


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint dict of ``path``, format-checked; raises on a missing, corrupt or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise MapNotFoundError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises RuntimeError, UnpicklingError, EOFError, zipfile errors...
        reason = " ".join(str(exc).split())[:160]
        raise PredictorError(f"checkpoint {path} cannot be read: truncated, corrupt or not a weights-only torch file ({type(exc).__name__}: {reason})") from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise PredictorError(f"{path} is not a senseexpo_gym checkpoint (no 'format': {CHECKPOINT_FORMAT!r} entry)")
    missing = [key for key in _REQUIRED_KEYS if key not in payload]
    if missing:
        raise PredictorError(f"checkpoint {path} lacks the field(s) {missing}")
    if payload["format_version"] != CHECKPOINT_FORMAT_VERSION:
        raise PredictorError(f"checkpoint {path} has format version {payload['format_version']!r}; this library reads {CHECKPOINT_FORMAT_VERSION}")
    return payload


def load_checkpoint(
    path: str | Path, expected_arch: str | None = None, expected_config: Mapping[str, Any] | None = None
) -> tuple[ConfiguredNet, dict[str, Any]]:
    """Rebuild the network saved in ``path``; returns ``(model in eval mode, metadata)``.

    ``metadata`` holds ``arch``, ``config`` (dict) and ``extra``. ``expected_arch`` /
    ``expected_config`` (fields that must match) reject a checkpoint of another network or shape.
    """
    path = Path(path)
    payload = read_checkpoint(path)
    arch, config_dict = payload["arch"], payload["config"]
    if expected_arch is not None and arch != expected_arch:
        raise PredictorError(f"checkpoint {path} holds architecture {arch!r}, expected {expected_arch!r}")
    if expected_config is not None:
        _check_config_matches(path, config_dict, expected_config)
    try:
        model = build_network(arch, config_dict)
    except ConfigError as exc:
        raise PredictorError(f"checkpoint {path}: its config does not build a {arch!r} network: {exc}") from exc
    _load_state(path, model, payload["state_dict"])
    model.eval()
    return model, {"arch": arch, "config": dict(config_dict), "extra": payload["extra"]}


def checkpoint_temperature(meta: Mapping[str, Any], path: str | Path = "<checkpoint>") -> float:
    """The temperature stored in a checkpoint's metadata (``extra["temperature"]``), 1.0 when absent.

    ``meta`` is the metadata :func:`load_checkpoint` returns (or the raw payload). A stored value
    that is not a finite number > 0 raises :class:`PredictorError`.
    """
    extra = meta.get("extra") or {}
    value = extra.get("temperature", 1.0) if isinstance(extra, Mapping) else 1.0
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (value > 0 and value < float("inf")):
        raise PredictorError(f"checkpoint {path}: extra['temperature'] must be a finite number > 0, got {value!r}")
    return float(value)


def load_weights_into(path: str | Path, model: ConfiguredNet) -> dict[str, Any]:
    """Load the weights of ``path`` into the existing ``model``; rejects another architecture or config."""
    path = Path(path)
    payload = read_checkpoint(path)
    if payload["arch"] != model.arch_name:
        raise PredictorError(f"checkpoint {path} holds architecture {payload['arch']!r}, but the model is {model.arch_name!r}")
    _check_config_matches(path, payload["config"], model.config.to_dict())
    _load_state(path, model, payload["state_dict"])
    return {"arch": payload["arch"], "config": dict(payload["config"]), "extra": payload["extra"]}


def load_matching_weights(path: str | Path, model: ConfiguredNet, prune_decoder: bool = False) -> dict[str, list[str]]:
    """Copy into ``model`` every tensor of checkpoint ``path`` whose name and shape match; the rest stay as they are.

    With ``prune_decoder`` a model whose U-Net decoder is narrower than the checkpoint's gets its decoder and head
    pruned from the checkpoint's (:meth:`UNetBackbone.pruned_decoder_state`, listed as ``pruned``) instead of fresh.
    Returns the names ``loaded``, ``pruned`` and those left ``fresh``; a checkpoint of another architecture, or one
    sharing no tensor with the model, is refused (nothing would be initialised)."""
    path = Path(path)
    payload = read_checkpoint(path)
    if payload["arch"] != model.arch_name:
        raise PredictorError(f"init_matching_from {path}: architecture {payload['arch']!r}, the model is {model.arch_name!r}")
    own = model.state_dict()
    source = payload["state_dict"]
    matching = {name: tensor for name, tensor in source.items() if name in own and own[name].shape == tensor.shape}
    if not matching:
        raise PredictorError(f"init_matching_from {path}: no tensor matches the model's names and shapes")
    pruned: dict[str, torch.Tensor] = {}
    if prune_decoder:
        backbone = getattr(model, "backbone", None)
        if not isinstance(backbone, UNetBackbone):
            raise PredictorError(f"init_matching_from {path}: prune_decoder needs a U-Net decoder, {model.arch_name!r} has none")
        wider = {name[len("backbone."):]: tensor for name, tensor in source.items() if name.startswith("backbone.")}
        try:
            pruned = {f"backbone.{name}": tensor for name, tensor in backbone.pruned_decoder_state(wider).items()}
        except (KeyError, IndexError, RuntimeError) as error:
            raise PredictorError(f"init_matching_from {path}: its decoder cannot be pruned to the model's ({error})") from error
        pruned = {name: tensor for name, tensor in pruned.items() if name not in matching}
    model.load_state_dict({**matching, **pruned}, strict=False)
    return {"loaded": sorted(matching), "pruned": sorted(pruned), "fresh": sorted(set(own) - set(matching) - set(pruned))}


def _check_config_matches(path: Path, saved: Mapping[str, Any], expected: Mapping[str, Any]) -> None:
    """Raise :class:`PredictorError` listing each expected config field whose saved value differs."""
    differences = [f"{key}: file has {saved.get(key, '<absent>')!r}, expected {value!r}" for key, value in expected.items() if _as_plain(saved.get(key)) != _as_plain(value)]
    if differences:
        raise PredictorError(f"checkpoint {path} has a different config: " + "; ".join(differences))


def _as_plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def _load_state(path: Path, model: ConfiguredNet, state_dict: Any) -> None:
    """``model.load_state_dict(strict=True)`` with missing / unexpected / mis-shaped tensors named in a PredictorError."""
    if not isinstance(state_dict, dict):
        raise PredictorError(f"checkpoint {path}: 'state_dict' is a {type(state_dict).__name__}, not a dict of tensors")
    own = model.state_dict()
    missing = sorted(set(own) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(own))
    mis_shaped = [
        f"{name} {tuple(state_dict[name].shape)} vs model {tuple(own[name].shape)}"
        for name in sorted(set(own) & set(state_dict))
        if not isinstance(state_dict[name], torch.Tensor) or state_dict[name].shape != own[name].shape
    ]
    if missing or unexpected or mis_shaped:
        parts = [f"{label} {items[:5]}{' ...' if len(items) > 5 else ''}" for label, items in (("missing", missing), ("unexpected", unexpected), ("mis-shaped", mis_shaped)) if items]
        raise PredictorError(f"checkpoint {path} does not fit {model.arch_name}[{getattr(model.config, 'size', '?')}]: " + "; ".join(parts))
    model.load_state_dict(state_dict, strict=True)


def _check_plain(value: Any, where: str) -> None:
    """Raise :class:`PredictorError` unless ``value`` is made only of weights_only-loadable plain values."""
    if value is None or isinstance(value, (bool, int, float, str, torch.Tensor)):
        return
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check_plain(item, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise PredictorError(f"checkpoint metadata {where} has a non-string key {key!r}")
            _check_plain(item, f"{where}[{key!r}]")
        return
    raise PredictorError(f"checkpoint metadata {where} is a {type(value).__name__}; only str, numbers, bools, None, lists, dicts and tensors are stored")
