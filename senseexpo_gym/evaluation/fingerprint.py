"""What an episode's result depends on, hashed so that resume reuses exactly the episodes it may.

An episode's *provenance* has four parts, each hashed on its own so a resumed run can say which
one changed:

* ``code``: the package version, and when the package runs from a git checkout the git tree hash
  of the package's committed files and a hash of their uncommitted changes (``git diff HEAD``):
  a commit that touches only docs, tests or benchmarks leaves it unchanged, so a long benchmark
  resumes across such commits, while any change to the package's code invalidates its episodes;
* ``env``: the full :class:`~senseexpo_gym.envs.config.ExplorationConfig` the env id and overrides
  build (preset defaults included, so a changed default counts);
* ``policy``: the policy name, its full config (defaults included) and the content SHA-256 of
  the weights a learned policy loads (``learned_frontier``), or, for a factory-built policy, its
  overrides and the factory's qualified name;
* ``checkpoints``: the SHA-256 of the *content* of every checkpoint file the env's predictor and
  the policy's predictors load (shipped ones included), and of the ONNX graph that runs one when
  ONNX Runtime does (:func:`~senseexpo_gym.predictors.torch_predictor.onnx_runtime_graph`), so a
  checkpoint retrained at the same path, or a change of runtime, invalidates exactly the
  episodes that used it.

The fingerprint is the hash of the four part hashes plus the start and seed.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import subprocess
from pathlib import Path
from typing import Any, Iterable, Mapping

from senseexpo_gym.atomic import content_sha256
from senseexpo_gym.errors import ConfigError

#: Provenance parts, in the order :func:`changed_parts` names them.
PARTS = ("code", "env", "policy", "checkpoints")


def short_hash(value: Any) -> str:
    """A 16-hex-digit SHA-256 of ``value``'s canonical JSON (objects count by their ``name`` or type)."""
    text = json.dumps(value, sort_keys=True, default=lambda o: getattr(o, "name", type(o).__name__))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def package_git_identity(package_dir: Path) -> dict[str, str | None]:
    """``package_tree``: the git tree hash of ``package_dir``'s committed files (``git rev-parse HEAD:<dir>``), and
    ``git_diff``: a hash of their uncommitted changes; both None outside a git checkout.

    Commits elsewhere in the repository leave both unchanged.
    """
    identity: dict[str, str | None] = {"package_tree": None, "git_diff": None}
    try:
        tree = subprocess.run(["git", "-C", str(package_dir), "rev-parse", "HEAD:./"], capture_output=True, text=True, timeout=10)
        if tree.returncode == 0:
            diff = subprocess.run(["git", "-C", str(package_dir), "diff", "HEAD", "--", "."],
                                  capture_output=True, timeout=30)
            identity["package_tree"] = tree.stdout.strip()
            identity["git_diff"] = hashlib.sha256(diff.stdout).hexdigest()[:16] if diff.stdout else None
    except (OSError, subprocess.SubprocessError):  # no git on this machine: the version alone identifies the code
        pass
    return identity


@functools.lru_cache(maxsize=1)
def code_identity() -> dict[str, Any]:
    """Package version plus :func:`package_git_identity` of the installed package."""
    from senseexpo_gym import __version__

    return {"package_version": __version__, **package_git_identity(Path(__file__).resolve().parents[1])}


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The checkout's commit (for reports only: the fingerprint uses :func:`code_identity`'s package tree)."""
    package_dir = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "-C", str(package_dir), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return commit.stdout.strip() if commit.returncode == 0 else None


def checkpoint_files(spec: Any) -> list[Path]:
    """The checkpoint files a predictor spec loads: a path, a shipped name (or its ``-calibrated`` form), or a list of them,
    each followed by the ONNX graph that runs it when ONNX Runtime will.

    Non-file predictors (``none``, ``smoothing``, ``oracle``, instances, entry points) load none:
    the code identity covers them.
    """
    from senseexpo_gym.predictors.calibrated import CALIBRATED_SUFFIX
    from senseexpo_gym.predictors.pretrained import PRETRAINED, pretrained_checkpoint_path
    from senseexpo_gym.predictors.registry import CHECKPOINT_SUFFIXES

    if isinstance(spec, (list, tuple)):
        return [path for member in spec for path in checkpoint_files(member)]
    checkpoint = None
    if isinstance(spec, Path) or (isinstance(spec, str) and spec.endswith(CHECKPOINT_SUFFIXES)):
        checkpoint = Path(spec).expanduser()
    elif isinstance(spec, str):
        base = spec[: -len(CALIBRATED_SUFFIX)] if spec.endswith(CALIBRATED_SUFFIX) else spec
        if base in PRETRAINED:
            checkpoint = pretrained_checkpoint_path(base)
    if checkpoint is None:
        return []
    graph = _runtime_graph(checkpoint)
    return [checkpoint] if graph is None else [checkpoint, graph]


def _runtime_graph(checkpoint: Path) -> Path | None:
    """The ONNX graph ``runtime="auto"`` runs for ``checkpoint`` (None for a missing checkpoint: :func:`file_sha256` reports it)."""
    from senseexpo_gym.predictors.torch_predictor import onnx_runtime_graph

    return onnx_runtime_graph(checkpoint) if checkpoint.is_file() else None


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's content (:func:`~senseexpo_gym.atomic.content_sha256`); a clear error when it is missing."""
    try:
        return content_sha256(path)
    except OSError as exc:
        raise ConfigError(f"checkpoint {path} cannot be read ({exc.strerror or exc}); pass an existing checkpoint file") from exc


def checkpoint_hashes(specs: Iterable[Any]) -> dict[str, str]:
    """``{file path: content SHA-256}`` of every checkpoint the given predictor specs load."""
    return {str(path): file_sha256(path) for spec in specs for path in checkpoint_files(spec)}


def policy_identity(name: str, overrides: Mapping[str, Any], factory_name: str | None) -> dict[str, Any]:
    """The policy's name and full config (defaults included); a factory-built policy by its overrides and factory."""
    from senseexpo_gym.policies import POLICY_NAMES, policy_config

    settings = {k: v for k, v in overrides.items() if k != "predictor"}
    identity: dict[str, Any] = {}
    if factory_name is None and name in POLICY_NAMES:
        config = policy_config(name, **settings)
        settings = dataclasses.asdict(config)
        weights = config.weights_path() if hasattr(config, "weights_path") else None
        if weights is not None and Path(weights).is_file():  # a learned policy's weights count by content
            identity["weights_sha256"] = file_sha256(weights)
    return {"name": name, "config": settings, "factory": factory_name, "predictor": overrides.get("predictor"), **identity}


def provenance(env_config: Any, policy: dict[str, Any], predictor_specs: Iterable[Any]) -> dict[str, str]:
    """The four part hashes of :data:`PARTS` for one (env config, policy identity, predictors) combination."""
    env_data = env_config.to_dict() if hasattr(env_config, "to_dict") else dict(env_config)
    return {
        "code": short_hash(code_identity()),
        "env": short_hash(env_data),
        "policy": short_hash(policy),
        "checkpoints": short_hash(checkpoint_hashes(predictor_specs)),
    }


def episode_fingerprint(parts: Mapping[str, str], start: int | None, seed: int) -> str:
    """The fingerprint of an episode: its provenance part hashes, start and seed."""
    return short_hash({"parts": dict(parts), "start": start, "seed": seed})


def changed_parts(stored: Mapping[str, str] | None, current: Mapping[str, str]) -> list[str]:
    """Which provenance parts differ between a stored episode and the current job (all of them for an old file without any)."""
    if not stored:
        return ["an older file without provenance"]
    return [part for part in PARTS if stored.get(part) != current.get(part)]


def describe_code() -> str:
    """One line naming the code identity (for the CLI's resume report)."""
    identity = code_identity()
    commit = git_commit()
    where = f"commit {commit[:10]}, package tree {identity['package_tree'][:10]}" if commit and identity["package_tree"] else "no git"
    dirty = f" + uncommitted changes {identity['git_diff']}" if identity["git_diff"] else ""
    return f"senseexpo_gym {identity['package_version']} ({where}{dirty})"


__all__ = [
    "PARTS", "short_hash", "code_identity", "package_git_identity", "git_commit", "checkpoint_files", "file_sha256", "checkpoint_hashes", "policy_identity",
    "provenance", "episode_fingerprint", "changed_parts", "describe_code",
]
