"""Which predictors an episode ran with, as results report them: summary columns and the policy name's ``@`` marks.

Every episode record (and so every row of ``summaries.csv``) carries the four columns of
:data:`~senseexpo_gym.evaluation.results.PREDICTOR_COLUMNS`:

* ``env_predictor``: the env's predictor spec as given (a registered name, a checkpoint path, an
  instance's ``name``);
* ``env_predictor_sha256``: the SHA-256 of that checkpoint file's content, empty for a predictor
  that loads no file (``none``, ``smoothing``, the oracles, instances, entry points);
* ``policy_predictors`` / ``policy_predictors_sha256``: the same for what the policy is given:
  its own ``predictor`` override when it names one (MapEx-style's LaMa-S, an ensemble), else
  the env's predictor. Several predictors (an ensemble) are joined with ``;``, their hashes in
  the same order.

A policy that ran with a benchmark-only predictor (one that reads the ground truth:
:func:`~senseexpo_gym.predictors.registry.is_benchmark_only`, i.e. ``oracle`` and ``oracle-map``),
whether the env's or its own, carries ``@<predictor>`` in its name whatever the entry point
(``senseexpo-bench``, :func:`~senseexpo_gym.evaluation.runner.evaluate`, the benchmark scripts), so
no table can show an oracle row under a plain policy name.
"""

from __future__ import annotations

from typing import Any, Iterable

from senseexpo_gym.evaluation.fingerprint import checkpoint_files, file_sha256
from senseexpo_gym.evaluation.results import PREDICTOR_SEPARATOR, predictor_label
from senseexpo_gym.predictors.registry import is_benchmark_only

#: Joins the members of an ensemble (and their hashes) in one column.
SEPARATOR = PREDICTOR_SEPARATOR


def predictor_sha256(spec: Any) -> str:
    """The content SHA-256 of the checkpoint file a spec loads ("" when it loads none; ``;``-joined for a list)."""
    if isinstance(spec, (list, tuple)):
        return SEPARATOR.join(predictor_sha256(member) for member in spec)
    files = checkpoint_files(spec) if spec is not None else []
    return file_sha256(files[0]) if files else ""  # files[1], when present, is the ONNX graph derived from it


def predictor_columns(env_predictor: Any, policy_predictor: Any = None) -> dict[str, str]:
    """The four predictor columns of an episode: the env's predictor, and the policy's own (``None``: it gets the env's)."""
    own = env_predictor if policy_predictor is None else policy_predictor
    return {
        "env_predictor": predictor_label(env_predictor),
        "env_predictor_sha256": predictor_sha256(env_predictor),
        "policy_predictors": predictor_label(own),
        "policy_predictors_sha256": predictor_sha256(own),
    }


def with_predictor_suffix(name: str, predictor: str) -> str:
    """``name@predictor``, or ``name`` unchanged when one of its ``@`` parts already is ``predictor``."""
    return name if predictor in name.split("@")[1:] else f"{name}@{predictor}"


def benchmark_policy_name(name: str, predictor_specs: Iterable[Any]) -> str:
    """``name`` with ``@<predictor>`` for each benchmark-only predictor among ``predictor_specs`` (lists count by member)."""
    for spec in predictor_specs:
        for member in spec if isinstance(spec, (list, tuple)) else [spec]:
            if member is not None and is_benchmark_only(member):
                name = with_predictor_suffix(name, predictor_label(member))
    return name


__all__ = ["SEPARATOR", "predictor_label", "predictor_sha256", "predictor_columns", "with_predictor_suffix", "benchmark_policy_name"]
