"""MAHGAC learns cooperative navigation (N = 3) to a clearly better success rate than a random team."""

from __future__ import annotations

import pytest
import torch as th
from _easy_navigation import (
    assert_beats_random,
    easy_navigation,
    evaluate,
    navigation_env,
    random_team,
)

from sb3_graphmarl.mahgac.mahgac import MAHGAC


@pytest.mark.slow
def test_mahgac_beats_a_random_team_on_cooperative_navigation():
    # Over seeds 0-5 this setting ends at 0.15 (seed 1, mean return -22.8) and 0.30-0.39 success
    # (sampled actions, 400 episodes; seed 0: -19.2), against the random team's 0.094 and -25.7. At 8k
    # team steps it was 0.15-0.25: MAHGAC learns this task more slowly than G2ANet on the same trainer.
    th.set_num_threads(1)
    task = easy_navigation()
    env = navigation_env(task)
    small = {"hidden_dim": 32, "n_heads": 2}
    model = MAHGAC(
        "HGATPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=20_000,
        learning_starts=400,
        batch_size=128,
        tau=0.01,
        gamma=0.95,
        train_freq=1,
        gradient_steps=1,
        ent_coef=0.05,
        reward_centering=False,  # the setting its seeds were checked with
        policy_kwargs={"features_extractor_kwargs": small, "critic_kwargs": small, "net_arch": [32]},
        seed=0,
    )
    model.learn(16_000)
    env.close()
    trained = evaluate(lambda obs: model.predict(obs, deterministic=False)[0], task)
    assert_beats_random(trained, random_team(task))
