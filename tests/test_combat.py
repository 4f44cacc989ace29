"""The combat simulator: SMAC's contract (dims, layouts, masks, reward, termination), dynamics and errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import graphmarl_envs
from graphmarl_envs import combat_v0
from graphmarl_envs.combat import engine
from graphmarl_envs.combat.batched import CombatBatch
from graphmarl_envs.combat.maps import MAPS

BENCHMARK_MAPS = ["2s3z", "3s5z", "8m", "8m_vs_9m"]

# SMAC's per-map dimensions (obs, state, actions, episode limit, max_reward)
SMAC_DIMS = {
    "8m": (80, 168, 14, 120, 640),
    "8m_vs_9m": (85, 179, 15, 120, 695),
    "2s3z": (80, 120, 11, 120, 1020),
    "3s5z": (128, 216, 14, 150, 1510),
    "3m": (30, 48, 9, 60, 365),
    "5m_vs_6m": (55, 98, 12, 70, 530),
    "3s_vs_5z": (48, 68, 11, 250, 1000),
}


def random_legal_actions(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Uniform over each agent's available actions, for masks of shape (B, N, A)."""
    return (rng.random(mask.shape) * mask).argmax(-1)


def isolate(env: CombatBatch, keep: list[int], world: int = 0) -> None:
    """Remove every unit not in ``keep`` from a world, as if it had died before the episode started."""
    for u in range(len(env.unit_types)):
        if u not in keep:
            env.alive[world, u] = False
            env.hp[world, u] = env.shield[world, u] = 0.0
    na = env.n_allies
    env.enemy_death_counted[world] = ~env.alive[world, na:]
    env.enemy_health[world] = np.where(env.alive[world, na:], env.enemy_health[world], 0.0)


@pytest.mark.parametrize("map_name", sorted(MAPS))
def test_dims_match_smac(map_name):
    obs_dim, state_dim, n_actions, limit, max_reward = SMAC_DIMS[map_name]
    env = combat_v0.parallel_env(map_name=map_name)
    obs, _ = env.reset(seed=0)
    agent = env.agents[0]
    assert env.observation_space(agent)["observation"].shape == (obs_dim,)
    assert obs[agent]["observation"].shape == (obs_dim,)
    assert env.state().shape == (state_dim,) == env.state_space.shape
    assert env.action_space(agent).n == n_actions
    assert env.batched.episode_limit == limit
    assert env.batched.max_reward == max_reward


@pytest.mark.parametrize("map_name", BENCHMARK_MAPS)
def test_pettingzoo_api(map_name):
    parallel_api_test(combat_v0.parallel_env(map_name=map_name), num_cycles=300)


@pytest.mark.parametrize("map_name", BENCHMARK_MAPS)
def test_pettingzoo_seed(map_name):
    # PettingZoo's seed test samples actions without masks: let the units ignore unavailable orders
    parallel_seed_test(lambda: combat_v0.parallel_env(map_name=map_name, invalid_actions="ignore"), num_cycles=200)


def test_agent_names_and_ordering():
    env = combat_v0.parallel_env("3s5z")
    assert env.possible_agents == [f"stalker_{i}" for i in range(3)] + [f"zealot_{i}" for i in range(5)]


def test_unit_type_one_hots_follow_smac():
    """Allied stalker = [1, 0]; SMAC's enemy ids are ordered zealot-first, so an enemy stalker is [0, 1]."""
    env = CombatBatch("3s5z")
    view = env.reset(seed=0)
    lay = env.obs_layout
    own = view.obs[0, 0, -lay["own_features"]:]  # agent 0 is a stalker
    assert own.tolist() == [1.0, 1.0, 1.0, 0.0]  # hp, shield, one-hot stalker
    own_zealot = view.obs[0, 3, -lay["own_features"]:]
    assert own_zealot[-2:].tolist() == [0.0, 1.0]
    s_ally, s_enemy = 4 + 1 + 2, 3 + 1 + 2
    ally_rows = view.state[0, : 8 * s_ally].reshape(8, s_ally)
    enemy_rows = view.state[0, 8 * s_ally: 8 * s_ally + 8 * s_enemy].reshape(8, s_enemy)
    assert ally_rows[:3, -2:].tolist() == [[1, 0]] * 3 and ally_rows[3:, -2:].tolist() == [[0, 1]] * 5
    assert enemy_rows[:3, -2:].tolist() == [[0, 1]] * 3 and enemy_rows[3:, -2:].tolist() == [[1, 0]] * 5


def test_observation_layout_of_a_visible_enemy():
    env = CombatBatch("2s3z")
    env.reset(seed=0)
    isolate(env, keep=[0, 5])  # allied stalker 0 and enemy stalker 0
    env.pos[0, 0] = (10.0, 16.0)
    env.pos[0, 5] = (13.0, 20.0)
    view = env.observe()
    f_e = env.obs_layout["enemy_features"]
    block = view.obs[0, 0, 4: 4 + f_e]
    np.testing.assert_allclose(block, [1.0, 5 / 9, 3 / 9, 4 / 9, 1.0, 1.0, 0.0, 1.0], rtol=1e-6)
    assert not view.obs[0, 0, 4 + f_e:4 + 5 * f_e].any()  # dead enemies: zero blocks
    env.pos[0, 5] = (19.0, 16.0)  # distance 9: outside sight (strictly less than 9 is seen)
    assert not env.observe().obs[0, 0, 4: 4 + f_e].any()


def test_move_mask_at_corridor_edges():
    env = CombatBatch("3m")
    env.reset(seed=0)
    env.pos[0, 3:] = (30.0, 10.0)  # enemies out of the way
    cases = [  # (x, y) -> (north, south, east, west)
        ((10.0, 22.9), (1, 1, 1, 1)),
        ((10.0, 23.1), (0, 1, 1, 1)),
        ((10.0, 9.0), (1, 1, 1, 1)),
        ((10.0, 8.9), (1, 0, 1, 1)),
        ((30.9, 16.0), (1, 1, 1, 1)),
        ((31.1, 16.0), (1, 1, 0, 1)),
        ((0.5, 16.0), (1, 1, 1, 1)),  # int(-0.5) == 0: still pathable, as in SMAC
    ]
    for (x, y), expected in cases:
        env.pos[0, 0] = (x, y)
        view = env.observe()
        assert tuple(view.action_mask[0, 0, 2:6].astype(int)) == expected, (x, y)
        assert tuple(view.obs[0, 0, :4].astype(int)) == expected


def test_attack_mask_uses_shoot_range_and_life():
    env = CombatBatch("3m")
    env.reset(seed=0)
    env.pos[0, 0] = (10.0, 16.0)
    env.pos[0, 3] = (16.0, 16.0)  # exactly 6: available
    env.pos[0, 4] = (16.01, 16.5)  # just beyond
    env.pos[0, 5] = (11.0, 16.0)
    env.alive[0, 5] = False
    mask = env.observe().action_mask[0, 0]
    assert mask[6] and not mask[7] and not mask[8]


def test_dead_agent_gets_zero_obs_and_noop_only():
    env = CombatBatch("8m")
    env.reset(seed=0)
    env.alive[0, 2] = False
    view = env.observe()
    assert not view.obs[0, 2].any()
    assert view.action_mask[0, 2].tolist() == [True] + [False] * 13
    assert not view.action_mask[0, [0, 1], 0].any()  # no-op is illegal while alive
    s_ally = 4
    assert not view.state[0, 2 * s_ally: 3 * s_ally].any()


def _focus_fire(view, n_enemies: int) -> np.ndarray:
    """Every live agent attacks the lowest-index attackable enemy, else walks east (towards the enemy)."""
    mask = view.action_mask
    attack = mask[..., engine.N_MOVE_ACTIONS:]
    target = np.where(attack.any(-1), engine.N_MOVE_ACTIONS + attack.argmax(-1), engine.EAST)
    return np.where(view.alive, target, engine.NOOP)


def test_complete_win_returns_exactly_twenty():
    """A full wipe of the enemy without shield regeneration returns the scale rate (20), as in SMAC."""
    env = CombatBatch("3m")
    view = env.reset(seed=3)
    env.damage[env.n_allies:] = 0.0  # harmless enemies: the allies must win
    total, steps = 0.0, 0
    while True:
        step = env.step(_focus_fire(view, env.n_enemies))
        total += float(step.reward[0])
        steps += 1
        view = step
        if step.terminated[0] or step.truncated[0]:
            break
    assert step.info["battle_won"][0] and step.terminated[0] and not step.truncated[0]
    assert step.info["dead_enemies"][0] == 3
    assert total == pytest.approx(20.0, abs=1e-5)


def test_idle_team_loses_to_attack_move():
    env = CombatBatch("3m")
    view = env.reset(seed=0)
    enemy_x0 = env.pos[0, 3:, 0].mean()
    stop = np.full((1, 3), engine.STOP)
    for t in range(env.episode_limit):
        step = env.step(np.where(view.alive, stop, engine.NOOP))
        view = step
        if t == 3:
            assert env.pos[0, 3:, 0].mean() < enemy_x0 - 3.0  # enemies attack-move towards the allies
        if step.terminated[0]:
            break
    assert step.terminated[0] and not step.info["battle_won"][0]
    assert step.info["dead_allies"][0] == 3 and step.info["dead_enemies"][0] == 0



@pytest.mark.parametrize("pursuit", [False, True])
def test_enemies_attack_move_to_the_spawn_unless_they_pursue(pursuit):
    """A survivor beyond the enemies' scan range outlasts the battle, unless the enemies pursue it."""
    env = CombatBatch("3m", spawn_jitter=0.0, enemy_pursuit=pursuit)
    env.reset(seed=0)
    isolate(env, keep=[0, 3])
    env.pos[0, 0] = (30.0, 9.0)  # in the corner behind the enemy, out of its way to the spawn
    env.observe()
    view = env.observe()
    for _ in range(env.episode_limit):
        step = env.step(np.where(view.alive, engine.STOP, engine.NOOP))
        view = step
        if step.terminated[0] or step.truncated[0]:
            break
    if pursuit:
        assert step.terminated[0] and not env.alive[0, 0]
    else:
        assert step.truncated[0] and not step.terminated[0] and env.alive[0, 0]
        np.testing.assert_allclose(env.pos[0, 3], engine.ATTACK_POINT, atol=1.0)  # idling at the spawn



def test_spawn_formation_is_fixed_unless_shuffled():
    """By default, as in SMAC, every battle starts in the same formation (up to the team's shift)."""
    formations = {}
    for shuffle in (False, True):
        env = CombatBatch("3s5z", num_worlds=6, **({"spawn_shuffle": True} if shuffle else {}))
        env.reset(seed=list(range(6)))
        teams = (env.pos[:, :8], env.pos[:, 8:])  # each team's own shift cancels out
        formations[shuffle] = np.concatenate([team - team.mean(axis=1, keepdims=True) for team in teams], axis=1)
    np.testing.assert_allclose(formations[False], formations[False][:1].repeat(6, axis=0), atol=1e-9)
    assert not np.allclose(formations[True], formations[True][:1].repeat(6, axis=0))
    env = CombatBatch("3s5z")
    env.reset(seed=0)
    stalkers, zealots = env.pos[0, :3], env.pos[0, 3:8]  # the map's unit order fills the grid row by row
    assert stalkers[:, 1].max() < zealots[:, 1].min()

def test_spawn_and_pursuit_switches_must_be_bools():
    for name in ("enemy_pursuit", "spawn_shuffle"):
        with pytest.raises(TypeError, match=name):
            CombatBatch("3m", **{name: "yes"})

def test_time_limit_is_truncation_not_termination():
    env = CombatBatch("3m", episode_limit=5)
    view = env.reset(seed=0)
    for _ in range(5):
        step = env.step(np.where(view.alive, engine.STOP, engine.NOOP))
        view = step
    assert step.truncated[0] and not step.terminated[0] and not step.info["battle_won"][0]


def _duel(map_name: str, ally: int, enemy: int, gap: float) -> CombatBatch:
    env = CombatBatch(map_name)
    env.reset(seed=0)
    isolate(env, keep=[ally, enemy])
    env.pos[0, ally] = (15.0, 16.0)
    env.pos[0, enemy] = (15.0 + gap, 16.0)
    env.observe()
    return env


def test_damage_model_shields_armor_bonus_and_multi_hit():
    # allied stalker (0) vs enemy zealot (2s3z enemy slot 2 -> unit 7), touching
    env = _duel("2s3z", ally=0, enemy=7, gap=1.2)
    actions = np.zeros((1, 5), np.int64)
    actions[0, 0] = engine.N_MOVE_ACTIONS + 2
    env.step(actions)
    # stalker: 13 per hit, zealot is light (no bonus): 50 shield -> 37; zealot: 2 hits x 8 on 80 shield -> 64
    assert env.shield[0, 7] == pytest.approx(37.0)
    assert env.shield[0, 0] == pytest.approx(64.0)
    assert env.hp[0, 0] == 80.0 and env.hp[0, 7] == 100.0

    # stalker vs stalker: +5 against armored; once shields are gone, hit points take damage minus armor
    env = _duel("2s3z", ally=0, enemy=5, gap=3.0)
    env.shield[0, 5] = 0.0
    env.since_hit[0, 5] = 0.0  # recently hit: no shield regeneration during the step
    actions[0, 0] = engine.N_MOVE_ACTIONS + 0
    env.step(actions)
    assert env.hp[0, 5] == pytest.approx(80.0 - (13 + 5 - 1))

    # marine vs marine: 6 damage, no armor
    env = _duel("3m", ally=0, enemy=3, gap=5.0)
    env.step(np.array([[engine.N_MOVE_ACTIONS, 0, 0]]))
    assert env.hp[0, 3] == pytest.approx(39.0)


def test_units_walk_into_weapon_range_before_firing():
    env = _duel("3m", ally=0, enemy=3, gap=6.0)  # attackable (<= 6) but beyond weapon reach 5.75
    env.order[0, 3] = engine.IDLE  # keep the enemy still
    env.target[0, 3] = -1
    env.speed[3] = 0.0
    env.step(np.array([[engine.N_MOVE_ACTIONS, 0, 0]]))
    d = np.linalg.norm(env.pos[0, 0] - env.pos[0, 3])
    assert d == pytest.approx(5.0 + 2 * 0.375, abs=1e-6)
    assert env.hp[0, 3] < 45.0


def test_shield_regeneration_after_delay():
    env = _duel("2s3z", ally=0, enemy=5, gap=20.0)
    env.shield[0, 0] = 10.0
    env.since_hit[0, 0] = 0.0
    env.speed[5] = 0.0
    stop = np.array([[engine.STOP, 0, 0, 0, 0]])
    for _ in range(19):  # 9.5 s without damage: nothing regenerates yet
        env.step(stop)
    assert env.shield[0, 0] == pytest.approx(10.0)
    for _ in range(4):  # to 11.5 s: 2 shield per second from the tick that reaches 10 s
        env.step(stop)
    assert env.shield[0, 0] == pytest.approx(10.0 + 2.0 * (11.5 - 10.0 + engine.DT))


def test_units_do_not_overlap_and_stay_in_corridor():
    env = CombatBatch("8m")
    view = env.reset(seed=1)
    north = np.full((1, 8), engine.NORTH)
    for _ in range(10):
        view = env.step(np.where(view.action_mask[0, :, engine.NORTH], north, engine.STOP))
    y = env.pos[0, :8, 1]
    assert (y <= engine.CORRIDOR_Y_MAX - 0.375 + 1e-9).all()
    d = np.linalg.norm(env.pos[0, :8, None] - env.pos[0, None, :8], axis=-1) + np.eye(8) * 10
    assert d.min() > 2 * 0.375 * 0.5  # separation keeps marines apart (pushes resolve most overlap)


def test_seeded_runs_are_deterministic_and_episodes_vary():
    def rollout(seed: int, n_steps: int = 200):
        env = CombatBatch("2s3z")
        view = env.reset(seed=seed)
        rng = np.random.default_rng(123)
        trace = []
        for _ in range(n_steps):
            step = env.step(random_legal_actions(view.action_mask, rng))
            trace.append((step.obs.copy(), step.state.copy(), float(step.reward[0])))
            view = env.reset(world_ids=[0]) if (step.terminated[0] or step.truncated[0]) else step
        return trace

    a, b = rollout(7), rollout(7)
    for (oa, sa, ra), (ob, sb, rb) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(sa, sb)
        assert ra == rb
    starts = {CombatBatch("2s3z").reset(seed=s).state.tobytes() for s in range(5)}
    assert len(starts) == 5  # spawn jitter: every seed is a different battle


def test_batch_equals_separate_worlds():
    B, seed, steps = 4, 11, 150
    batch = CombatBatch("3s5z", num_worlds=B)
    singles = [CombatBatch("3s5z") for _ in range(B)]
    view = batch.reset(seed=seed)
    single_views = [s.reset(seed=seed + i) for i, s in enumerate(singles)]
    rngs = [np.random.default_rng(100 + i) for i in range(B)]
    for _ in range(steps):
        actions = np.stack([random_legal_actions(view.action_mask[i:i + 1], rngs[i])[0] for i in range(B)])
        step = batch.step(actions)
        for i, s in enumerate(singles):
            one = s.step(actions[i:i + 1])
            np.testing.assert_array_equal(step.obs[i], one.obs[0])
            np.testing.assert_array_equal(step.state[i], one.state[0])
            assert step.reward[i] == one.reward[0] and step.terminated[i] == one.terminated[0]
            if one.terminated[0] or one.truncated[0]:
                single_views[i] = s.reset()
        done = np.flatnonzero(step.terminated | step.truncated)
        view = batch.reset(world_ids=done) if done.size else step


def test_bad_input_errors_are_clear():
    with pytest.raises(ValueError, match=r"unknown map 'nope'.*3s5z"):
        CombatBatch("nope")
    env = CombatBatch("3m")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(1, 3\)"):
        env.step(np.zeros((1, 2), np.int64))
    with pytest.raises(ValueError, match=r"outside \[0, 9\)"):
        env.step(np.array([[1, 1, 9]]))
    with pytest.raises(ValueError, match=r"marine_0.*no-op.*reserved for dead agents"):
        env.step(np.array([[0, 1, 1]]))
    with pytest.raises(ValueError, match=r"marine_1.*attack enemy 2.*out of shooting range"):
        env.step(np.array([[1, 8, 1]]))
    env.alive[0, 2] = False
    env.observe()
    with pytest.raises(ValueError, match=r"marine_2.*agent is dead"):
        env.step(np.array([[1, 1, 1]]))
    env = CombatBatch("3m", episode_limit=1)
    env.reset(seed=0)
    env.step(np.ones((1, 3), np.int64))
    with pytest.raises(ValueError, match=r"episode has ended; call reset"):
        env.step(np.ones((1, 3), np.int64))


def test_ignore_mode_keeps_orders_and_counts():
    env = CombatBatch("3m", invalid_actions="ignore")
    env.reset(seed=0)
    step = env.step(np.array([[0, 8, 1]]))  # no-op while alive and an out-of-range attack
    assert step.info["invalid_actions"][0] == 2


def test_parallel_env_errors_and_infos():
    env = combat_v0.parallel_env("3m")
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="no action given"):
        env.step({"marine_0": 1})
    with pytest.raises(ValueError, match="not in the episode"):
        env.step({"marine_0": 1, "marine_1": 1, "marine_2": 1, "ghost": 1})
    _, rewards, terms, truncs, infos = env.step({a: 1 for a in env.agents})
    assert set(infos["marine_0"]) >= {"battle_won", "dead_allies", "dead_enemies"}
    assert obs["marine_0"]["action_mask"].dtype == np.int8


def test_render_rgb_array():
    env = combat_v0.parallel_env("3s5z", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    for _ in range(5):
        obs, *_ = env.step({a: 4 if obs[a]["action_mask"][4] else 1 for a in env.agents})
    assert not np.array_equal(first, env.render())
    with pytest.raises(ValueError, match="render_mode"):
        combat_v0.parallel_env("3m").render()


def test_gym_ids_registered_for_every_map():
    for m in MAPS:
        assert f"graphmarl/Combat-{m}-v0" in gym.registry
    env = gym.make("graphmarl/Combat-8m-v0")
    obs, _ = env.reset(seed=0)
    assert obs["obs"].shape == (8, 80) and obs["state"].shape == (168,) and obs["action_mask"].shape == (8, 14)
    assert graphmarl_envs.make_batched("graphmarl/Combat-2s3z-v0", num_worlds=3).num_worlds == 3


def test_render_human_mode_on_a_virtual_display(monkeypatch):
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = combat_v0.parallel_env("3m", render_mode="human")
    obs, _ = env.reset(seed=0)
    assert env.render() is None
    env.step({a: 1 for a in env.agents})  # human mode redraws the window every step
    assert env._window is not None
    env.close()
    assert env._window is None


@pytest.mark.parametrize("map_name", ["3m", "2s3z"])
def test_entity_graph_view_is_the_observation_split_into_units(map_name):
    env = CombatBatch(map_name, num_worlds=2, graph_obs=True)
    view = env.reset(seed=0)
    lay = env.obs_layout
    n_allies, n_enemies = lay["n_allies"], lay["n_enemies"]
    f_e, f_a, f_o = lay["enemy_features"], lay["ally_features"], lay["own_features"]
    n_entities, width = n_allies + n_enemies, max(4 + f_o, f_a, f_e)
    assert env.extra_spaces["entities"].shape == (n_entities, width)
    groups = [graphmarl_envs.batched.GROUP_SELF] + [graphmarl_envs.batched.GROUP_TEAMMATE] * (n_allies - 1)
    groups += [graphmarl_envs.batched.GROUP_OPPONENT] * n_enemies
    space = env.extra_spaces["entity_group"]
    assert space.low.tolist() == space.high.tolist() == groups  # fixed per slot
    isolate(env, keep=[0, 1, n_allies], world=1)  # world 1: one ally and one enemy left alive
    view = env.observe()
    for b in range(2):
        for i in range(n_allies):
            obs, entities = view.obs[b, i], view.extras["entities"][b, i]
            own = obs[-f_o:]
            np.testing.assert_array_equal(entities[0], np.pad(np.concatenate([obs[:4], own]), (0, width - 4 - f_o)))
            allies = obs[4 + n_enemies * f_e : -f_o].reshape(n_allies - 1, f_a)
            enemies = obs[4 : 4 + n_enemies * f_e].reshape(n_enemies, f_e)
            np.testing.assert_array_equal(entities[1:n_allies, :f_a], allies)
            np.testing.assert_array_equal(entities[n_allies:, :f_e], enemies)
            assert not entities[1:n_allies, f_a:].any() and not entities[n_allies:, f_e:].any()
            # Real: the agent itself, and the allies and enemies that are alive and in sight.
            others = [j for j in range(n_allies) if j != i] + list(range(n_allies, n_entities))
            seen = [
                env.alive[b, u] and np.linalg.norm(env.pos[b, u] - env.pos[b, i]) < engine.SIGHT_RANGE for u in others
            ]
            expected = [True] + [bool(s) and bool(env.alive[b, i]) for s in seen]
            assert view.extras["entity_mask"][b, i].astype(bool).tolist() == expected
    assert CombatBatch(map_name).extra_spaces == {}  # off by default: nothing is computed
    parallel = combat_v0.parallel_env(map_name, obs_mode="graph")
    observations, _ = parallel.reset(seed=0)
    assert set(observations[parallel.agents[0]]) == {"obs", "entities", "entity_mask", "entity_group"}
