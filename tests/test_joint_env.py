"""The joint-layout contract of ``graphmarl_envs.joint`` and its single-world env ``JointEnv``."""

import gymnasium as gym
import numpy as np
import pytest
from _toy_envs import ToyBatchedEnv
from graphmarl_envs.joint import (
    JointEnv,
    add_success_alias,
    joint_observation_space,
    joint_spaces,
    resolve_invalid_actions,
    team_infos,
)
from gymnasium import spaces
from graphmarl_envs.registry import register_batched, resolved_options
from stable_baselines3.common.env_checker import check_env

from sb3_graphmarl.adapters import make_joint_vec_env

register_batched("toy_joint_test", ToyBatchedEnv, gym_id="graphmarl/ToyJointTest-v0")


def first_available(obs):
    return np.argmax(obs["action_mask"], axis=1)


@pytest.mark.filterwarnings("ignore:Your observation .* has an unconventional shape")
def test_check_env_passes():
    check_env(JointEnv(ToyBatchedEnv(), invalid_action="first_available"))


def test_spaces_and_keys():
    env = JointEnv("toy_joint_test", n_agents=4, n_actions=6)
    obs, _ = env.reset(seed=1)
    assert set(obs) == {"obs", "state", "action_mask", "alive", "teammates_alive"}
    assert obs["obs"].shape == (4, 8) and obs["obs"].dtype == np.float32
    assert obs["action_mask"].shape == (4, 6) and obs["action_mask"].dtype == np.int8
    assert obs["alive"].dtype == np.int8 and obs["alive"].all()
    assert env.observation_space.contains(obs)
    assert list(env.action_space.nvec) == [6] * 4
    assert env.action_masks().shape == (24,)
    assert env.action_masks().dtype == bool


def test_unavailable_action_raises_with_names():
    env = JointEnv(ToyBatchedEnv())
    obs, _ = env.reset(seed=0)
    bad = first_available(obs)
    bad[1] = 0  # the no-op is illegal for a live agent
    with pytest.raises(ValueError, match=r"agent 1 \(agent_1\): action 0 is not available"):
        env.step(bad)


def test_first_available_replaces_and_counts():
    env = JointEnv(ToyBatchedEnv(), invalid_action="first_available")
    obs, _ = env.reset(seed=0)
    actions = first_available(obs)
    actions[0] = 0
    _, _, _, _, info = env.step(actions)
    assert info["invalid_actions"] == 1


def test_truncated_and_terminated_are_apart():
    env = JointEnv(ToyBatchedEnv(episode_limit=3, death_times=(None, None, None)))
    obs, _ = env.reset(seed=0)
    flags = []
    for _ in range(3):
        obs, _, terminated, truncated, info = env.step(first_available(obs))
        flags.append((terminated, truncated))
    assert flags == [(False, False), (False, False), (False, True)]
    assert info["battle_won"] is False and info["is_success"] is False

    env = JointEnv(ToyBatchedEnv(episode_limit=5, death_times=(2, 2, 2)))
    obs, _ = env.reset(seed=0)
    obs, _, terminated, truncated, _ = env.step(first_available(obs))
    assert (terminated, truncated) == (False, False)
    obs, _, terminated, truncated, _ = env.step(first_available(obs))
    assert (terminated, truncated) == (True, False)
    assert not obs["alive"].any()


def test_win_is_a_termination_with_battle_won():
    env = JointEnv(ToyBatchedEnv(win_score=0.5, death_times=(None, None, None)))
    obs, _ = env.reset(seed=3)
    target = int(np.argmax(obs["obs"][0, :5]))
    _, reward, terminated, truncated, info = env.step(np.full(3, target))
    assert reward == pytest.approx(1.0)
    assert terminated and not truncated
    assert info["battle_won"] is True and info["is_success"] is True


def test_seeded_reset_replays():
    def rollout(seed):
        env = JointEnv(ToyBatchedEnv())
        obs, _ = env.reset(seed=seed)
        trace = [obs["obs"].copy()]
        for _ in range(6):
            obs, _, terminated, truncated, _ = env.step(first_available(obs))
            trace.append(obs["state"].copy())
            if terminated or truncated:
                break
        return trace

    a, b, c = rollout(5), rollout(5), rollout(6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_render_and_space_helper_agree():
    env = JointEnv(ToyBatchedEnv(n_agents=2), render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (8, 16, 3) and frame.dtype == np.uint8
    assert joint_observation_space(ToyBatchedEnv(n_agents=2)) == env.observation_space


def test_bad_arguments():
    with pytest.raises(ValueError, match="invalid_action"):
        JointEnv(ToyBatchedEnv(), invalid_action="ignore")
    with pytest.raises(ValueError, match="2 worlds"):
        JointEnv(ToyBatchedEnv(num_worlds=2))
    with pytest.raises(ValueError, match="unknown environment"):
        JointEnv("no_such_map")
    env = JointEnv(ToyBatchedEnv())
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.ones(3, int))
    with pytest.raises(ValueError, match="shape"):
        resolve_invalid_actions(np.ones((1, 2), int), np.ones((1, 3, 4), np.int8), "raise")


def test_registered_combat_id_matches_the_batched_vec_env():
    env = gym.make("graphmarl/Combat-3m-v0")
    venv = make_joint_vec_env("graphmarl/Combat-3m-v0", n_envs=2, seed=0)
    assert env.observation_space == venv.observation_space
    assert env.action_space == venv.action_space
    obs, _ = env.reset(seed=0)
    assert np.array_equal(obs["obs"], venv.reset()["obs"][0])


def test_success_alias_is_added_only_where_the_win_alone_is_reported():
    assert add_success_alias({"battle_won": True}) == {"battle_won": True, "is_success": True}
    assert add_success_alias({"battle_won": True, "is_success": False})["is_success"] is False
    assert add_success_alias({"episode_length": 3}) == {"episode_length": 3}
    info = {"battle_won": [False, True]}  # the per-world columns of team_infos
    assert add_success_alias(info) is info and info["is_success"] == [False, True]


def test_team_infos_give_python_scalars_the_alias_and_per_agent_rewards():
    info = {"battle_won": np.array([True, False, True]), "episode_length": np.array([4, 5, 6])}
    agent_rewards = np.arange(6, dtype=np.float64).reshape(3, 2)
    infos = team_infos(info, [2, 0], agent_rewards)
    assert [i["battle_won"] for i in infos] == [True, True]
    assert [i["is_success"] for i in infos] == [True, True]
    assert type(infos[0]["episode_length"]) is int and infos[1]["episode_length"] == 4
    assert infos[0]["agent_rewards"].dtype == np.float32
    assert np.array_equal(infos[0]["agent_rewards"], [4.0, 5.0])
    assert team_infos({}, [0, 1]) == [{}, {}] and team_infos(info, []) == []


def test_joint_spaces_stack_extras_per_agent_and_refuse_core_keys():
    obs = spaces.Box(-np.ones((3, 4), np.float32), np.ones((3, 4), np.float32), dtype=np.float32)
    state = spaces.Box(-1, 1, (2, 5), np.float32)
    extra = spaces.Box(0, 1, (6, 2), np.float32)
    space = joint_spaces(obs, state, 7, {"entities": extra})
    assert set(space.spaces) == {"obs", "state", "action_mask", "alive", "entities"}
    assert space["state"].shape == (10,) and space["action_mask"].shape == (3, 7)
    assert space["action_mask"].dtype == space["alive"].dtype == np.int8
    assert space["entities"].shape == (3, 6, 2)
    with pytest.raises(ValueError, match="collides with a core key"):
        joint_spaces(obs, state, 7, {"alive": extra})
    with pytest.raises(TypeError, match="Box space per agent"):
        joint_spaces(obs, state, 7, {"entities": spaces.Discrete(3)})


def test_resolved_options_fill_in_every_default_of_the_registered_factory():
    combat = resolved_options("graphmarl/Combat-3s5z-v0", episode_limit=50)
    assert combat["map_name"] == "3s5z" and combat["episode_limit"] == 50 and combat["spawn_shuffle"] is False
    assert "num_worlds" not in combat
    assert resolved_options("polygon_formation", N=3)["n_max"] == 15
    assert resolved_options("someone/Else-v0", speed=2) == {"speed": 2}  # not ours: as given
    with pytest.raises(TypeError, match="spawn_shufle"):
        resolved_options("3m", spawn_shufle=True)
