"""The learning tests' easy task and their yardstick: a team beats a random one on cooperative navigation.

Episodes of 25 steps, success when any agent gets within 0.4 of a landmark (``success_rule="any"``): a
setting where some thousands of team steps of training make a clear difference at a CI budget.

A trained team is judged on two estimates, its success rate and its mean team return, each against the
random team's, and both are measured on enough episodes for a bar to mean something (400 test episodes;
1000 for the random team). The random team of three succeeds in 9.4% of 1000 episodes (mean return
-25.7), but in 4% of the first 100, which an earlier yardstick used: a trained rate of 0.09 passed there
for twice the random one. The return is the steadier of the two (each episode adds a continuous value,
not a coin), and a learner pulled the wrong way falls below the random team's."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import graphmarl_envs.mpe  # noqa: F401  (registers the batched MPE tasks)
import numpy as np

from sb3_graphmarl.adapters import make_joint_vec_env


def easy_navigation(n_agents: int = 3, **overrides: Any) -> dict[str, Any]:
    """The env kwargs of the easy setting with ``n_agents`` agents (and any option changed)."""
    return {
        "N": n_agents, "n_max": n_agents, "max_cycles": 25, "success_distance": 0.4, "success_rule": "any",
        **overrides,
    }


def navigation_env(env_kwargs: dict[str, Any], n_envs: int = 8, seed: int = 0):
    """A joint VecEnv of ``n_envs`` teams on that setting."""
    return make_joint_vec_env("cooperative_navigation", n_envs=n_envs, seed=seed, env_kwargs=env_kwargs)


def evaluate(
    act: Callable[[dict[str, np.ndarray]], np.ndarray],
    env_kwargs: dict[str, Any],
    n_episodes: int = 400,
    seed: int = 123,
) -> tuple[float, float]:
    """Success rate and mean team return of ``act(obs) -> actions`` over test episodes on fresh, seeded
    worlds."""
    env = navigation_env(env_kwargs, n_envs=20, seed=seed)
    obs, successes, returns = env.reset(), [], []
    running = np.zeros(env.num_envs)
    while len(successes) < n_episodes:
        obs, rewards, dones, infos = env.step(act(obs))
        running += rewards
        for i in np.flatnonzero(dones):
            successes.append(bool(infos[i]["is_success"]))
            returns.append(running[i])
            running[i] = 0.0
    env.close()
    return float(np.mean(successes[:n_episodes])), float(np.mean(returns[:n_episodes]))


def random_team(env_kwargs: dict[str, Any], n_episodes: int = 1000) -> tuple[float, float]:
    """Success rate and mean team return of a team acting uniformly at random (the five moves), the
    yardstick."""
    rng = np.random.default_rng(0)
    return evaluate(lambda obs: rng.integers(0, 5, size=obs["action_mask"].shape[:2]), env_kwargs, n_episodes)


def assert_beats_random(
    trained: tuple[float, float],
    random_team: tuple[float, float],
    success_gain: float | None = 0.05,
    return_gain: float = 2.0,
) -> None:
    """A mean team return at least ``return_gain`` above the random team's and a success rate at least
    ``success_gain`` above its (None: not judged), both ``(success rate, mean return)`` pairs of
    :func:`evaluate`."""
    (success, mean_return), (random_success, random_return) = trained, random_team
    message = f"trained (success, return) {trained} against the random team's {random_team}"
    assert mean_return >= random_return + return_gain, message
    assert success_gain is None or success >= random_success + success_gain, message
