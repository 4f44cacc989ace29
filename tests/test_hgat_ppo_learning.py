"""PPO + HGATPolicy learns cooperative navigation (N = 3) to a clearly better success rate than random.

The task is the shipped one (50-step episodes that end on success, Hungarian-matched coverage) with one
change for a CI budget: success needs every landmark matched within 0.2 instead of 0.1. A random team never
gets there; the trained one does in most episodes after 100k team steps (about 2 minutes on one core).
With an entropy bonus of 0.01, seeds 0-5 end at 0.59-0.84 (mean 0.74), so the 0.4 bar holds with margin on
any of them; without it the outcome was chaotic (seeds 0-2: 0.09-0.70, seed 0 moving from 0.70 to 0.09 with
float rounding alone), and a bar that only some seeds clear tests the seed, not the learner. This test
checks that the HGAT policy learns far beyond a random team; the attention's gradient is checked exactly
in ``test_nn_graph.py`` (a clamp that passed no gradient to each row's largest score, as torch 2.14's did,
still let seeds 0-2 reach 0.39-0.80 here, so no learning bar can stand in for that check).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO

from sb3_graphmarl import HGATPolicy, make_shared_vec_env

N_AGENTS = 3
NAVIGATION = {"N": N_AGENTS, "n_max": N_AGENTS, "success_distance": 0.2}


def navigation(n_envs: int, seed: int):
    return make_shared_vec_env(
        "cooperative_navigation", n_envs=n_envs, seed=seed, env_kwargs=NAVIGATION, global_view=True
    )


def success_rate(act: Callable[[object], np.ndarray], n_episodes: int = 64, seed: int = 123) -> float:
    """Success rate of ``act(obs) -> actions`` over test episodes on fresh, seeded worlds."""
    env = navigation(n_envs=16, seed=seed)
    obs, successes = env.reset(), []
    while len(successes) < n_episodes:
        obs, _, dones, infos = env.step(act(obs))
        # A team's slots end together; read the team's info from its first slot.
        successes += [bool(infos[i]["is_success"]) for i in np.flatnonzero(dones) if i % N_AGENTS == 0]
    env.close()
    return float(np.mean(successes[:n_episodes]))


@pytest.fixture
def one_thread():
    threads = th.get_num_threads()
    th.set_num_threads(1)  # seeded CPU runs are reproducible for a fixed thread count
    yield
    th.set_num_threads(threads)


@pytest.mark.slow
def test_hgat_ppo_beats_a_random_team_on_cooperative_navigation(one_thread):
    rng = np.random.default_rng(0)
    random_rate = success_rate(lambda obs: rng.integers(0, 5, size=len(obs["entities"])))

    model = PPO(
        HGATPolicy,
        navigation(n_envs=16, seed=0),
        n_steps=50,
        batch_size=600,
        n_epochs=5,
        learning_rate=1e-3,
        gamma=0.95,
        ent_coef=0.01,
        policy_kwargs={
            "features_extractor_kwargs": {"hidden_dim": 32, "n_heads": 2},
            "net_arch": {"pi": [64], "vf": [64]},
        },
        seed=0,
    )
    model.learn(100_000 * N_AGENTS)  # SB3 counts agent steps on the shared layout
    trained_rate = success_rate(lambda obs: model.predict(obs, deterministic=True)[0])

    assert random_rate <= 0.05, random_rate
    assert trained_rate >= 0.4, (trained_rate, random_rate)
