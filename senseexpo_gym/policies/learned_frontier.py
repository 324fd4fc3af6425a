"""``learned_frontier``: a trained network scores each candidate goal; the best filled slot is the goal.

The network, :class:`CandidateScorer`, sees one candidate at a time (its normalised features,
:mod:`senseexpo_gym.policies.candidates`) next to a summary of the whole offer (the masked mean and
max of every filled slot's features and the fraction of slots filled), so slots are interchangeable
and one set of weights serves any K. Its score is a small MLP's output plus a learned multiple of
the candidate's normalised SenseExpo utility: that prior makes the untrained network pick
SenseExpo's own choice, and training (MaskablePPO, :mod:`senseexpo_gym.research.train_rl` with
``--policy-net scorer``) learns where to depart from it. The critic reads the same summary.

The shipped weights (``policies/weights/learned_frontier.pt``, their model card beside them) are
plain PyTorch: running the policy needs neither stable-baselines3 nor sb3-contrib, and nothing is
downloaded. ``LearnedFrontierConfig.weights`` names another file written by ``senseexpo-train-rl``
(``scorer.pt``); a missing or mismatched file is refused with a :class:`ConfigError` naming it.
The candidates, commitment rule and macro-step budget are those of
:class:`~senseexpo_gym.policies.frontier_choice.FrontierChoicePolicy`, as in training.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from senseexpo_gym.core.planner_view import PlannerView
from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies.candidates import CANDIDATES_KEY, FEATURE_NAMES, MASK_KEY, CandidateSet
from senseexpo_gym.policies.frontier_choice import FrontierChoiceConfig, FrontierChoicePolicy

#: The shipped weights (and ``learned_frontier.md``, their model card, beside them).
SHIPPED_WEIGHTS = Path(__file__).with_name("weights") / "learned_frontier.pt"
#: Version of the weights file layout (:func:`save_scorer`).
SCORER_FORMAT = 1
_UTILITY_COLUMN = FEATURE_NAMES.index("utility_m2_per_m")
#: Frontier-choice settings a weights file's recipe records (and ``learned_frontier`` plays by unless told otherwise).
TRAINED_SETTINGS = ("num_candidates", "macro_step_budget", "visibility_gain")


class CandidateScorer(nn.Module):
    """Per-candidate scores (actor) and a value latent (critic) of a frontier-choice observation (module docstring).

    Input: ``candidates`` (B, K, F) normalised features and ``mask`` (B, K) 0/1. ``scores`` gives (B, K)
    logits (masked slots are left to the caller's mask); ``value_latent`` (B, hidden_units).
    """

    def __init__(self, num_features: int = len(FEATURE_NAMES), hidden_units: int = 64, prior_weight: float = 4.0) -> None:
        super().__init__()
        self.num_features = int(num_features)
        self.hidden_units = int(hidden_units)
        summary = 2 * self.num_features + 1
        self.score_net = nn.Sequential(nn.Linear(self.num_features + summary, hidden_units), nn.Tanh(),
                                       nn.Linear(hidden_units, hidden_units), nn.Tanh(), nn.Linear(hidden_units, 1))
        self.value_net = nn.Sequential(nn.Linear(summary, hidden_units), nn.Tanh(), nn.Linear(hidden_units, hidden_units), nn.Tanh())
        self.prior_weight = nn.Parameter(torch.tensor(float(prior_weight)))
        nn.init.zeros_(self.score_net[-1].weight)  # start as the prior: SenseExpo's choice
        nn.init.zeros_(self.score_net[-1].bias)

    @staticmethod
    def summary(candidates: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(B, 2F + 1): masked mean and max of the filled slots' features, and the fraction of slots filled."""
        m = mask.unsqueeze(-1)
        count = m.sum(dim=1).clamp_min(1.0)
        mean = (candidates * m).sum(dim=1) / count
        maximum = torch.where(m > 0, candidates, torch.full_like(candidates, -1.0)).amax(dim=1)
        return torch.cat([mean, maximum, mask.mean(dim=1, keepdim=True)], dim=1)

    def scores(self, candidates: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        context = self.summary(candidates, mask)
        per_slot = torch.cat([candidates, context.unsqueeze(1).expand(-1, candidates.shape[1], -1)], dim=-1)
        return self.score_net(per_slot).squeeze(-1) + self.prior_weight * candidates[..., _UTILITY_COLUMN]

    def value_latent(self, candidates: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.value_net(self.summary(candidates, mask))


def save_scorer(scorer: CandidateScorer, path: str | Path, **metadata: Any) -> Path:
    """Write the scorer's weights and settings (plus JSON-able ``metadata``: the recipe) atomically to ``path``."""
    from senseexpo_gym.atomic import atomic_write

    payload = {"format": SCORER_FORMAT, "features": list(FEATURE_NAMES), "hidden_units": scorer.hidden_units,
               "state_dict": {k: v.detach().cpu().clone() for k, v in scorer.state_dict().items()}, "metadata": dict(metadata)}
    return atomic_write(Path(path), lambda stream: torch.save(payload, stream))


def load_scorer(path: str | Path) -> tuple[CandidateScorer, dict[str, Any]]:
    """The scorer and its metadata from a :func:`save_scorer` file (a :class:`ConfigError` naming a missing or mismatched file)."""
    path = Path(path).expanduser()
    if not path.is_file():
        hint = " (the shipped weights are missing: reinstall senseexpo_gym)" if path == SHIPPED_WEIGHTS else ""
        raise ConfigError(f"learned_frontier weights {path}: no such file{hint}")
    return _load_scorer(str(path.resolve()), path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=4)
def _load_scorer(path: str, mtime_ns: int) -> tuple[CandidateScorer, dict[str, Any]]:
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the file's fault
        raise ConfigError(f"learned_frontier weights {path} cannot be read ({type(exc).__name__}: {exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != SCORER_FORMAT:
        raise ConfigError(f"learned_frontier weights {path}: not a scorer file of format {SCORER_FORMAT} "
                          "(write one with senseexpo-train-rl --policy-net scorer)")
    if list(payload.get("features", [])) != list(FEATURE_NAMES):
        raise ConfigError(f"learned_frontier weights {path} were trained on features {payload.get('features')}; "
                          f"this version offers {list(FEATURE_NAMES)}: retrain")
    scorer = CandidateScorer(len(FEATURE_NAMES), int(payload["hidden_units"]))
    try:
        scorer.load_state_dict(payload["state_dict"])
    except (RuntimeError, KeyError) as exc:
        raise ConfigError(f"learned_frontier weights {path} do not fit the scorer network ({exc})") from exc
    scorer.eval()
    return scorer, dict(payload.get("metadata", {}))


class ScorerChooser:
    """A :class:`CandidateScorer` as a frontier-choice chooser: the filled slot with the highest score."""

    def __init__(self, scorer: CandidateScorer) -> None:
        self.scorer = scorer

    def __call__(self, candidates: CandidateSet, observation: Any, view: PlannerView) -> int:
        entries = candidates.observation_entries()  # what the network saw in training: normalised features, 0/1 mask
        with torch.inference_mode():
            scores = self.scorer.scores(torch.from_numpy(entries[CANDIDATES_KEY])[None], torch.from_numpy(entries[MASK_KEY])[None])[0].numpy()
        return int(np.argmax(np.where(candidates.mask, scores, -np.inf)))


@dataclass(frozen=True)
class LearnedFrontierConfig(FrontierChoiceConfig):
    """Settings of ``learned_frontier``: the weights file, and the frontier-choice settings (None = as the weights were trained).

    Attributes:
        weights: a scorer file (``senseexpo-train-rl --policy-net scorer`` writes ``scorer.pt``); "" = the shipped weights.
        num_candidates / macro_step_budget / visibility_gain: as :class:`FrontierChoiceConfig`; None takes the
            value the weights' recipe records (the shipped ones: trained without the visibility feature, for speed).
    """

    num_candidates: int | None = None
    macro_step_budget: int | None = None
    visibility_gain: bool | None = None
    weights: str = ""

    def weights_path(self) -> Path:
        """The weights file this config loads (the shipped one when ``weights`` is "")."""
        return Path(self.weights).expanduser() if self.weights else SHIPPED_WEIGHTS

    def as_trained(self, recipe: dict[str, Any]) -> "LearnedFrontierConfig":
        """This config with every None setting taken from the weights' ``recipe`` (else :class:`FrontierChoiceConfig`'s default)."""
        defaults = FrontierChoiceConfig()
        return dataclasses.replace(self, **{name: recipe.get(name, getattr(defaults, name)) for name in TRAINED_SETTINGS
                                            if getattr(self, name) is None})

    def _check(self, name: str, value: Any) -> str | None:
        if name in TRAINED_SETTINGS and value is None:
            return None
        if name == "weights" and not isinstance(value, str):
            return "must be a path (a string); '' = the shipped weights"
        return super()._check(name, value)


class LearnedFrontierPolicy(FrontierChoicePolicy):
    """The shipped (or a given) :class:`CandidateScorer` choosing among the candidate goals (module docstring)."""

    name = "learned_frontier"

    def __init__(self, config: LearnedFrontierConfig | None = None) -> None:
        config = config or LearnedFrontierConfig()
        scorer, self.metadata = load_scorer(config.weights_path())
        super().__init__(ScorerChooser(scorer), config.as_trained(self.metadata))


__all__ = ["CandidateScorer", "LearnedFrontierConfig", "LearnedFrontierPolicy", "SCORER_FORMAT", "SHIPPED_WEIGHTS", "ScorerChooser",
           "load_scorer", "save_scorer"]
