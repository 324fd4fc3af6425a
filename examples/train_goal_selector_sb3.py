"""Train a goal selector with stable-baselines3 PPO on procedural houses (a starting point for RL work).

    python examples/train_goal_selector_sb3.py [--timesteps 4096] [--out runs/ppo_house.zip]

The policy sees the Dict observation (local observed window, local prediction, overview,
pose) and outputs a goal in [-1, 1]^2; the env drives there with its A* navigator and pays
the newly observed area in m^2. Small windows keep it CPU-friendly.

For the frontier-choice env (MaskablePPO over the top-K candidate goals) with vectorised envs,
checkpoints and resume, use ``senseexpo-train-rl`` (``--algo ppo`` trains this baseline there too).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import senseexpo_gym  # noqa: F401  registers the envs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=4096)
    parser.add_argument("--out", default="runs/ppo_house.zip")
    args = parser.parse_args()

    def make_env() -> gym.Env:
        return Monitor(gym.make("SenseExpo-House-v0", window_cells=64, overview_cells=64, max_steps=200, predictor="smoothing"))

    env = make_env()
    model = PPO("MultiInputPolicy", env, n_steps=512, batch_size=128, verbose=1, seed=0)
    model.learn(total_timesteps=args.timesteps, progress_bar=False)
    model.save(args.out)
    mean_reward, std_reward = evaluate_policy(model, make_env(), n_eval_episodes=3)
    print(f"saved {args.out}; mean episode reward (m^2 explored) {mean_reward:.1f} +- {std_reward:.1f}")


if __name__ == "__main__":
    main()
