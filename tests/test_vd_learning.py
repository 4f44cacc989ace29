"""Learning check (small): QMIX and G2ACG solve the two-step game that additive value decomposition cannot."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from test_vd_games import TwoStepGame, make_vec

from sb3_graphmarl.vd.algorithm import G2ACG, QMIX, ValueDecomposition


def greedy_return(model: ValueDecomposition) -> float:
    env = make_vec(TwoStepGame, n_envs=1)
    obs, state, total, done = env.reset(), None, 0.0, np.array([True])
    while True:
        actions, state = model.predict(obs, state=state, episode_start=done, deterministic=True)
        obs, reward, done, _ = env.step(actions)
        total += float(reward[0])
        if done[0]:
            return total


def train_on_two_step_game(
    mixer: str, seed: int = 0, algorithm: type[ValueDecomposition] = QMIX
) -> ValueDecomposition:
    # Uniform exploration throughout: the data do not favour the optimum, so only a mixer that can
    # represent the 2B payoff matrix values the 2B branch above the safe 7.
    model = algorithm(
        "GraphPolicy",
        make_vec(TwoStepGame, n_envs=4),
        seed=seed,
        learning_rate=3e-3,
        batch_size=32,
        target_update_interval=40,
        train_freq_episodes=2,
        exploration_initial_eps=1.0,
        exploration_final_eps=1.0,
        policy_kwargs=dict(mixer=mixer, hidden_dim=32, optimizer_class=th.optim.Adam),
    )
    return model.learn(2000)


@pytest.mark.slow
def test_qmix_reaches_the_optimum_where_vdn_settles_for_the_safe_branch() -> None:
    assert greedy_return(train_on_two_step_game("qmix")) == 8.0
    assert greedy_return(train_on_two_step_game("vdn")) == 7.0


@pytest.mark.slow
def test_g2acg_reaches_the_optimum_of_the_two_step_game() -> None:
    assert greedy_return(train_on_two_step_game("qmix", algorithm=G2ACG)) == 8.0


def greedy_win_rate(model: ValueDecomposition, map_name: str, n_episodes: int = 32, seed: int = 1000) -> float:
    """Test win rate over ``n_episodes`` greedy episodes on fresh battles (8 worlds at a time)."""
    from sb3_graphmarl import make_joint_vec_env

    env = make_joint_vec_env(map_name, n_envs=8, seed=seed)
    obs, state, starts, wins = env.reset(), None, np.ones(8, bool), []
    while len(wins) < n_episodes:
        actions, state = model.predict(obs, state=state, episode_start=starts, deterministic=True)
        obs, _, starts, infos = env.step(actions)
        wins += [float(info["battle_won"]) for info, done in zip(infos, starts) if done]
    return float(np.mean(wins[:n_episodes]))


@pytest.mark.slow
def test_qmix_wins_3m_battles_within_a_ci_budget() -> None:
    """Random play wins none of 32 battles on 3m; the reference profile wins some after 30k steps.

    Seeded runs replay exactly on one machine, but PyTorch does not promise that across CPUs, so the bar
    leaves room: on one 2-core x86 machine seeds 0 and 1 won 5/64 and 15/64 test battles at 30k steps
    (3/64 and 5/64 at 20k, too close to any bar above zero).
    """
    from sb3_graphmarl import make_joint_vec_env

    model = QMIX("GraphPolicy", make_joint_vec_env("3m", n_envs=1, seed=0), seed=0).learn(30_000)
    assert greedy_win_rate(model, "3m", n_episodes=64) >= 3 / 64
