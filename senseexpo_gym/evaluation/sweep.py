"""Parameter sweeps: a grid of policy parameters expanded into one labelled :class:`PolicySpec` per combination.

A sweep file (YAML, read with PyYAML; JSON is valid YAML too) names policies, each with a
mapping ``parameter: [values]`` of its config fields (:func:`senseexpo_gym.policies.policy_config`),
and optionally the seeds::

    policies:
      senseexpo_frontier: {gain_weight_m2_per_m: [0.5, 1.0, 2.0], switch_margin: [0.0, 0.2]}
      nearest_frontier: {}
    seeds: [0, 1, 2]

Every combination (the Cartesian product, in the file's order) becomes one policy named
``senseexpo_frontier[gain_weight_m2_per_m=0.5,switch_margin=0.2]``; a policy without parameters
keeps its plain name. A single value need not be a list; a parameter that itself takes a list
(``predictor`` as an ensemble) is written as a list of lists. The override ``predictor`` (a
predictor name or checkpoint for the policy's own predictor) may be swept like any parameter.
An unknown policy or parameter, an empty value list or a value the policy's config refuses is
a :class:`ConfigError` naming the policy, the parameter and the valid ones.
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.evaluation.runner import PolicySpec

#: The keys a sweep file may have.
SWEEP_KEYS = ("policies", "seeds")
#: Overrides every policy takes besides its config fields (see :class:`PolicySpec`).
EXTRA_PARAMETERS = ("predictor",)


@dataclass(frozen=True)
class Sweep:
    """An expanded sweep: one policy spec per grid point, and the file's seeds (None = not given)."""

    policies: list[PolicySpec]
    seeds: list[int] | None = None


def policy_parameters(policy: str) -> list[str]:
    """The parameters a sweep may set for registered ``policy``: its config fields and :data:`EXTRA_PARAMETERS`."""
    from senseexpo_gym.policies import policy_config

    return [f.name for f in dataclasses.fields(policy_config(policy))] + list(EXTRA_PARAMETERS)


def point_label(policy: str, point: Mapping[str, Any]) -> str:
    """A grid point's readable policy name, ``policy[a=1,b=x]``; the plain name without parameters."""
    if not point:
        return policy
    return f"{policy}[" + ",".join(f"{name}={_format_value(value)}" for name, value in point.items()) + "]"


def expand_grid(grid: Mapping[str, Mapping[str, Any] | None], where: str = "sweep grid") -> list[PolicySpec]:
    """One :class:`PolicySpec` per parameter combination of every policy in ``grid`` (``{policy: {parameter: values}}``)."""
    from senseexpo_gym.policies import POLICY_NAMES, policy_config

    if not isinstance(grid, Mapping) or not grid:
        raise ConfigError(f"{where}: 'policies' must map at least one policy name to its parameter grid, e.g. "
                          "{nearest_frontier: {}, senseexpo_frontier: {switch_margin: [0.0, 0.2]}}")
    specs: list[PolicySpec] = []
    for policy, parameters in grid.items():
        if policy not in POLICY_NAMES:
            raise ConfigError(f"{where}: unknown policy {policy!r}; known policies: {', '.join(POLICY_NAMES)}")
        parameters = {} if parameters is None else parameters
        if not isinstance(parameters, Mapping):
            raise ConfigError(f"{where}: policy {policy!r}: its grid must map parameter names to value lists, got {parameters!r}")
        valid = policy_parameters(policy)
        axes: dict[str, list[Any]] = {}
        for name, values in parameters.items():
            if name not in valid:
                close = difflib.get_close_matches(str(name), valid, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ConfigError(f"{where}: policy {policy!r} has no parameter {name!r}{hint}; its parameters: {', '.join(valid)}")
            axes[name] = list(values) if isinstance(values, (list, tuple)) else [values]
            if not axes[name]:
                raise ConfigError(f"{where}: policy {policy!r}, parameter {name!r}: the value list is empty")
        for combination in itertools.product(*axes.values()):
            point = dict(zip(axes, combination))
            label = point_label(policy, point)
            try:
                policy_config(policy, **{k: v for k, v in point.items() if k not in EXTRA_PARAMETERS})
            except (ConfigError, TypeError, ValueError) as exc:  # a config that validates its values refuses a bad one here
                raise ConfigError(f"{where}: {label}: {exc}") from exc
            specs.append(PolicySpec(label, point, base_policy=policy if point else None))
    labels = [spec.name for spec in specs]
    repeated = sorted({label for label in labels if labels.count(label) > 1})
    if repeated:
        raise ConfigError(f"{where}: the grid gives the same policy point twice: {', '.join(repeated)} (a value listed twice?)")
    return specs


def parse_sweep(data: Any, where: str = "sweep grid") -> Sweep:
    """The :class:`Sweep` of a loaded sweep document (``{"policies": {...}, "seeds": [...]}``)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: must be a mapping with keys {', '.join(SWEEP_KEYS)}, got {type(data).__name__}")
    unknown = [key for key in data if key not in SWEEP_KEYS]
    if unknown:
        raise ConfigError(f"{where}: unknown keys {unknown}; a sweep file has {', '.join(SWEEP_KEYS)}")
    if "policies" not in data:
        raise ConfigError(f"{where}: no 'policies' key (the policy grid)")
    seeds = data.get("seeds")
    if seeds is not None:
        seeds = seeds if isinstance(seeds, list) else [seeds]
        if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
            raise ConfigError(f"{where}: seeds = {data.get('seeds')!r}: must be a non-empty list of integers")
    return Sweep(expand_grid(data["policies"], where), seeds)


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and expand a sweep file (YAML or JSON); a :class:`ConfigError` naming the file when it is missing or malformed."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"sweep file {path} cannot be read ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"sweep file {path} is not a text (YAML) file") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"sweep file {path} is not valid YAML ({' '.join(str(exc).split())})") from exc
    return parse_sweep(data, f"sweep file {path}")


def _format_value(value: Any) -> str:
    """A value as it reads in a label: strings bare, everything else as compact JSON (0.5, true, [1,2])."""
    if isinstance(value, str):
        return value
    return json.dumps(value, separators=(",", ":"), default=str)


__all__ = ["SWEEP_KEYS", "EXTRA_PARAMETERS", "Sweep", "policy_parameters", "point_label", "expand_grid", "parse_sweep", "load_sweep"]
