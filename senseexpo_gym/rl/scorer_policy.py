"""The :class:`~senseexpo_gym.policies.learned_frontier.CandidateScorer` as a MaskablePPO policy (``--policy-net scorer``).

SB3's ``MultiInputPolicy`` flattens every observation entry into one MLP, so slot k of one offer
and slot k of the next share nothing but a position. :class:`CandidateScorerPolicy` reads only the
``candidates`` / ``candidate_mask`` entries and scores each slot with the same network: its action
logits are the scorer's per-slot scores (no extra linear layer), its value the critic head on the
offer's summary. Training it and then :func:`export_scorer` gives the plain-PyTorch weights file
``learned_frontier`` runs from (no stable-baselines3 needed at run time). Needs sb3-contrib.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from senseexpo_gym.errors import ConfigError
from senseexpo_gym.policies.candidates import CANDIDATES_KEY, MASK_KEY
from senseexpo_gym.policies.learned_frontier import CandidateScorer, save_scorer
from senseexpo_gym.rl.sb3_policy import maskable_ppo_class

maskable_ppo_class()  # sb3-contrib missing: a ConfigError saying how to install it, before the import below fails
from sb3_contrib.common.maskable.policies import MaskableMultiInputActorCriticPolicy  # noqa: E402


class CandidateFeaturesExtractor(BaseFeaturesExtractor):
    """The candidate features (B, K * F) followed by the mask (B, K); the windows and overview are not read."""

    def __init__(self, observation_space: spaces.Dict) -> None:
        if not isinstance(observation_space, spaces.Dict) or CANDIDATES_KEY not in observation_space.spaces:
            raise ConfigError(f"the scorer policy needs a frontier-choice observation with {CANDIDATES_KEY!r}, got {observation_space}")
        self.num_slots, self.num_features = observation_space[CANDIDATES_KEY].shape
        super().__init__(observation_space, features_dim=self.num_slots * (self.num_features + 1))

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([observations[CANDIDATES_KEY].flatten(1), observations[MASK_KEY]], dim=1)


class _ScorerHeads(nn.Module):
    """SB3's ``mlp_extractor`` contract (``forward_actor`` / ``forward_critic`` / latent sizes) over a :class:`CandidateScorer`."""

    def __init__(self, num_slots: int, num_features: int, hidden_units: int, prior_weight: float) -> None:
        super().__init__()
        self.num_slots, self.num_features = num_slots, num_features
        self.scorer = CandidateScorer(num_features, hidden_units, prior_weight)
        self.latent_dim_pi = num_slots
        self.latent_dim_vf = hidden_units

    def _split(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        k, f = self.num_slots, self.num_features
        return features[:, : k * f].reshape(-1, k, f), features[:, k * f :]

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        return self.scorer.scores(*self._split(features))

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        return self.scorer.value_latent(*self._split(features))

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)


class CandidateScorerPolicy(MaskableMultiInputActorCriticPolicy):
    """MaskablePPO policy whose logits are :class:`CandidateScorer` scores (module docstring)."""

    def __init__(self, *args: Any, hidden_units: int = 64, prior_weight: float = 4.0, **kwargs: Any) -> None:
        self.hidden_units = int(hidden_units)
        self.prior_weight = float(prior_weight)
        kwargs.setdefault("features_extractor_class", CandidateFeaturesExtractor)
        kwargs.setdefault("ortho_init", False)  # the scorer initialises itself (zero residual: the prior's choice)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        extractor = self.features_extractor
        self.mlp_extractor = _ScorerHeads(extractor.num_slots, extractor.num_features, self.hidden_units, self.prior_weight)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        self.action_net = nn.Identity()  # the scores are the logits
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "hidden_units": self.hidden_units, "prior_weight": self.prior_weight}

    @property
    def scorer(self) -> CandidateScorer:
        return self.mlp_extractor.scorer


def export_scorer(model: Any, path: str | Path, **metadata: Any) -> Path:
    """Write a trained model's scorer as a ``learned_frontier`` weights file (a :class:`ConfigError` for another policy)."""
    policy = getattr(model, "policy", None)
    if not isinstance(policy, CandidateScorerPolicy):
        raise ConfigError(f"only a --policy-net scorer model can be exported as learned_frontier weights, got {type(policy).__name__}")
    return save_scorer(policy.scorer, path, **metadata)


__all__ = ["CandidateFeaturesExtractor", "CandidateScorerPolicy", "export_scorer"]
