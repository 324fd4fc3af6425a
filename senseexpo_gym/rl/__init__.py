"""Learned goal selectors: the frontier-choice env, the training-map pool, and trained models as evaluation policies.

* :mod:`~senseexpo_gym.rl.frontier_choice`: ``SenseExpo-FrontierChoice-v0`` and its variants, a
  macro-step env whose action is one of the top-K candidate goals
  (:mod:`senseexpo_gym.policies.candidates`);
* :mod:`~senseexpo_gym.rl.map_pool`: the KTH XML *training* floors (never the test floors) and mixes
  with procedural floors, one inner env per floor;
* :mod:`~senseexpo_gym.rl.sb3_policy`: a stable-baselines3 model zip as an
  :class:`~senseexpo_gym.policies.base.ExplorationPolicy` (``senseexpo-bench --policies rl:PATH``);
* :mod:`~senseexpo_gym.rl.scorer_policy`: the per-candidate scorer of ``learned_frontier`` as a
  MaskablePPO policy (``senseexpo-train-rl --policy-net scorer``, the default), and its export.

Training (``senseexpo-train-rl``) lives in :mod:`senseexpo_gym.research.train_rl`. Nothing here
imports stable-baselines3 or sb3-contrib until a model is loaded.
"""
