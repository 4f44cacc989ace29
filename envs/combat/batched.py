"""``CombatBatch``: B independent SMAC-like battles stepped together.

The interface is SMAC's (observation, state, availability mask, reward, termination), with the
defaults of SMAC's ``StarCraft2Env``: all-health observations, no last action in observations, last
actions in the state, shaped reward scaled so that a complete win totals 20. One difference, on
purpose: reaching the episode limit is a *truncation*, not a termination (SMAC reports it as
terminated, which makes value targets treat a time-out like a death).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from gymnasium import spaces

from graphmarl_envs.batched import (
    GROUP_OPPONENT,
    GROUP_SELF,
    GROUP_TEAMMATE,
    BatchedMultiAgentEnv,
    BatchObs,
    BatchStep,
)
from graphmarl_envs.checks import check_float, check_int, integer_actions
from graphmarl_envs.combat import engine
from graphmarl_envs.combat.maps import MapSpec, get_map
from graphmarl_envs.combat.units import ARMORED, UNIT_TYPES

ALLY_SPAWN = (9.0, 16.0)
ENEMY_SPAWN = (23.0, 16.0)
SPAWN_GAP = 0.05
KILL_REWARD = 10.0
WIN_REWARD = 200.0


def action_name(action: int) -> str:
    """Human-readable name of a SMAC action index."""
    names = ["no-op", "stop", "move north", "move south", "move east", "move west"]
    return names[action] if action < engine.N_MOVE_ACTIONS else f"attack enemy {action - engine.N_MOVE_ACTIONS}"


class CombatBatch(BatchedMultiAgentEnv):
    """A batch of ``num_worlds`` battles on one map.

    :param map_name: one of ``graphmarl_envs.combat.maps.MAPS`` (2s3z, 3s5z, 8m, 8m_vs_9m, 3m, 5m_vs_6m, 3s_vs_5z)
    :param num_worlds: number of worlds B stepped together
    :param spawn_jitter: half-width of the uniform shift of each team's spawn point; together with the
        shuffled spawn slots, the weapon-cooldown jitter and the random unit update order it makes every
        episode a different battle (as SC2 is), all drawn from the seeded generators. At most
        :meth:`max_spawn_jitter` (about 6 to 7 on the SMAC maps), which keeps every unit in the corridor
    :param reward_scale_rate: the episode return of a complete win (SMAC's ``reward_scale_rate``), > 0
    :param episode_limit: steps before truncation, a positive integer (None: the map's SMAC limit)
    :param invalid_actions: ``"raise"`` (default, as SMAC does): an unavailable action raises a
        ``ValueError`` naming the agent, the action and why. ``"ignore"``: an unavailable action is
        dropped and the unit keeps its current order, as SC2 does with a command it cannot carry out;
        ``info["invalid_actions"]`` counts them per world. Meant for learners and test harnesses that
        sample without masks.
    :param graph_obs: also emit the entity-graph view of the observation in ``BatchObs.extras`` (spaces
        in ``extra_spaces``; see :meth:`entity_graph`), for models that attend over units
    :param spawn_shuffle: each episode places a team's units on its spawn grid in the map's unit order,
        stalkers before zealots (False, default), or in a random order (True). SMAC's map creates the units
        with SC2's own packing around the spawn point, the same formation every episode, and SMAClite
        fills its grid in unit order; on maps with two unit types the shuffle changes which units stand in
        front from one battle to the next, which makes 2s3z and 3s5z much harder to learn (QMIX on 3s5z:
        ``benchmarks/results/smac_calibration/README.md``).
    :param enemy_pursuit: an enemy without a target attack-moves towards the nearest live agent rather
        than to the learning team's spawn. Not SMAC's scripted behaviour (one attack-move to the spawn, then
        SC2's auto-acquire), whose survivors can wait out a battle beyond the enemies' scan range: a
        diagnostic of how much that waiting shapes learning.
    """

    metadata = {"render_modes": ["rgb_array"], "name": "combat_v0"}
    info_keys = ("battle_won", "dead_allies", "dead_enemies", "episode_length", "invalid_actions")

    def __init__(
        self,
        map_name: str = "3s5z",
        num_worlds: int = 1,
        spawn_jitter: float = 0.5,
        reward_scale_rate: float = 20.0,
        episode_limit: int | None = None,
        invalid_actions: str = "raise",
        graph_obs: bool = False,
        enemy_pursuit: bool = False,
        spawn_shuffle: bool = False,
    ) -> None:
        if invalid_actions not in ("raise", "ignore"):
            raise ValueError(f"invalid_actions must be 'raise' or 'ignore', got {invalid_actions!r}")
        self.invalid_actions = invalid_actions
        if not isinstance(enemy_pursuit, (bool, np.bool_)):
            raise TypeError(f"enemy_pursuit must be a bool, got {enemy_pursuit!r}")
        self.enemy_pursuit = bool(enemy_pursuit)
        if not isinstance(spawn_shuffle, (bool, np.bool_)):
            raise TypeError(f"spawn_shuffle must be a bool, got {spawn_shuffle!r}")
        self.spawn_shuffle = bool(spawn_shuffle)
        if num_worlds < 1:
            raise ValueError(f"num_worlds must be >= 1, got {num_worlds}")
        self.map: MapSpec = get_map(map_name)
        self.map_name = map_name
        self.num_worlds = num_worlds
        self.episode_limit = (
            self.map.episode_limit if episode_limit is None else check_int("episode_limit", episode_limit, 1)
        )
        m = self.map
        self.n_agents = self.n_allies = m.n_allies
        self.n_enemies = m.n_enemies
        self.n_actions = engine.N_MOVE_ACTIONS + m.n_enemies
        self.unit_types = [UNIT_TYPES[t] for t in m.ally_types + m.enemy_types]
        counters: dict[str, int] = {}
        self.agent_names = []
        for t in m.ally_types:
            self.agent_names.append(f"{t}_{counters.get(t, 0)}")
            counters[t] = counters.get(t, 0) + 1

        self._build_unit_tables()
        self.spawn_jitter = check_float("spawn_jitter", spawn_jitter, 0.0, self.max_spawn_jitter())
        bits = m.unit_type_bits
        sh_a, sh_e = int(m.ally_shields), int(m.enemy_shields)
        #: feature counts of the observation blocks, for models that split observations into entities
        self.obs_layout = {
            "n_allies": m.n_allies,
            "n_enemies": m.n_enemies,
            "move_features": 4,
            "enemy_features": 5 + sh_e + bits,
            "ally_features": 5 + sh_a + bits,
            "own_features": 1 + sh_a + bits,
        }
        lay = self.obs_layout
        self.obs_dim = (4 + m.n_enemies * lay["enemy_features"] + (m.n_allies - 1) * lay["ally_features"]
                        + lay["own_features"])
        self.state_dim = (m.n_allies * (4 + sh_a + bits) + m.n_enemies * (3 + sh_e + bits)
                          + m.n_allies * self.n_actions)
        self.max_reward = (KILL_REWARD * m.n_enemies + WIN_REWARD
                           + sum(u.hp + u.shield for u in self.unit_types[m.n_allies:]))
        self.reward_scale_rate = check_float("reward_scale_rate", reward_scale_rate, 0.0, low_open=True)

        self.observation_space = spaces.Box(-1.0, 1.0, (self.obs_dim,), np.float32)
        self.state_space = spaces.Box(-1.0, 1.0, (self.state_dim,), np.float32)
        self.graph_obs = bool(graph_obs)
        self._build_entity_view()

        B, U = num_worlds, len(self.unit_types)
        self.pos = np.zeros((B, U, 2))
        self.hp = np.zeros((B, U))
        self.shield = np.zeros((B, U))
        self.cooldown = np.zeros((B, U))
        self.since_hit = np.zeros((B, U))
        self.alive = np.zeros((B, U), dtype=np.bool_)
        self.order = np.zeros((B, U), dtype=np.int64)
        self.order_target = np.zeros((B, U), dtype=np.int64)
        self.order_point = np.zeros((B, U, 2))
        self.target = np.full((B, U), -1, dtype=np.int64)
        self.last_action = np.full((B, self.n_agents), -1, dtype=np.int64)
        self.steps = np.zeros(B, dtype=np.int64)
        self.enemy_health = np.zeros((B, self.n_enemies))
        self.enemy_death_counted = np.zeros((B, self.n_enemies), dtype=np.bool_)
        self.ended = np.ones(B, dtype=np.bool_)
        self._obs = np.zeros((B, self.n_agents, self.obs_dim), np.float32)
        self._state = np.zeros((B, self.state_dim), np.float32)
        self._mask = np.zeros((B, self.n_agents, self.n_actions), np.bool_)
        self._rngs: list[np.random.Generator] = [np.random.default_rng() for _ in range(B)]

    def _build_entity_view(self) -> None:
        """Where each entity of the entity-graph view takes its features from in the flat observation."""
        lay = self.obs_layout
        n_allies, n_enemies = lay["n_allies"], lay["n_enemies"]
        move, f_e, f_a, f_o = lay["move_features"], lay["enemy_features"], lay["ally_features"], lay["own_features"]
        enemies_at = move
        allies_at = enemies_at + n_enemies * f_e
        own_at = allies_at + (n_allies - 1) * f_a
        columns = [list(range(move)) + list(range(own_at, own_at + f_o))]  # the agent: [move | own]
        columns += [list(range(allies_at + k * f_a, allies_at + (k + 1) * f_a)) for k in range(n_allies - 1)]
        columns += [list(range(enemies_at + e * f_e, enemies_at + (e + 1) * f_e)) for e in range(n_enemies)]
        self.n_entity_features = max(len(c) for c in columns)
        # Column obs_dim is a zero appended to the observation: the right padding of narrower entities.
        self._entity_columns = np.array(
            [c + [self.obs_dim] * (self.n_entity_features - len(c)) for c in columns], dtype=np.int64
        )
        groups = [GROUP_SELF] + [GROUP_TEAMMATE] * (n_allies - 1) + [GROUP_OPPONENT] * n_enemies
        self._entity_groups = np.array(groups, dtype=np.int64)
        n_entities = len(groups)
        self.extra_spaces = (
            {
                "entities": spaces.Box(-1.0, 1.0, (n_entities, self.n_entity_features), np.float32),
                "entity_mask": spaces.Box(0, 1, (n_entities,), np.int8),
                # Each slot's group is fixed: the bounds say which groups the map has.
                "entity_group": spaces.Box(self._entity_groups, self._entity_groups, dtype=np.int64),
            }
            if self.graph_obs
            else {}
        )

    def entity_graph(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """The entity-graph view of SMAC observations, as the MPE tasks lay it out: per agent the slots
        ``[self | n_allies - 1 allies | n_enemies enemies]`` (groups ``self``, ``teammates``,
        ``opponents``, fixed per slot). The agent's entity holds its move-availability and own features
        ``[move | own]``; an ally's or enemy's entity holds its block of the observation, in the
        observation's order. Entities narrower than the widest are zero-padded on the right. An ally or
        enemy is real (``entity_mask`` 1) when it is alive and in sight, which is when SMAC gives it
        non-zero features; the agent's own entity is always real.

        :param obs: ``(B, N, obs_dim)`` observations
        :return: ``entities`` ``(B, N, E, F)`` float32, ``entity_mask`` ``(B, N, E)`` int8 and
            ``entity_group`` ``(B, N, E)`` int64
        """
        padded = np.concatenate([obs, np.zeros(obs.shape[:-1] + (1,), obs.dtype)], axis=-1)
        entities = padded[..., self._entity_columns]
        mask = (entities != 0).any(axis=-1)
        mask[..., 0] = True
        return {
            "entities": entities,
            "entity_mask": mask.astype(np.int8),
            "entity_group": np.broadcast_to(self._entity_groups, mask.shape).copy(),
        }

    def _build_unit_tables(self) -> None:
        m, ut = self.map, self.unit_types
        col = lambda attr: np.array([getattr(u, attr) for u in ut], dtype=np.float64)  # noqa: E731
        self.hp_max, self.shield_max, self.armor = col("hp"), col("shield"), col("armor")
        self.damage, self.bonus_damage = col("damage"), col("bonus_damage")
        self.hits = np.array([u.hits for u in ut], dtype=np.int64)
        self.weapon_range, self.weapon_cooldown = col("weapon_range"), col("cooldown")
        self.speed, self.radius = col("speed"), col("radius")
        self.max_cooldown = col("max_cooldown_loops")
        self.bonus_vs_armored = np.array([u.bonus_attribute == ARMORED for u in ut])
        self.is_armored = np.array([ARMORED in u.attributes for u in ut])
        self.type_onehot = np.zeros((len(ut), m.unit_type_bits))
        for k, u in enumerate(ut):
            ids = m.ally_type_ids if k < m.n_allies else m.enemy_type_ids
            if ids:
                self.type_onehot[k, ids[u.name]] = 1.0

    # -- episodes ---------------------------------------------------------------------------------

    def reset(self, seed: int | Sequence[int] | None = None,
              world_ids: Sequence[int] | np.ndarray | None = None) -> BatchObs:
        ids, seeds = self._resolve_reset_targets(self.num_worlds, seed, world_ids)
        na = self.n_allies
        for b, s in zip(ids, seeds):
            if s is not None:
                self._rngs[b] = np.random.default_rng(s)
            rng = self._rngs[b]
            self.pos[b, :na] = self._spawn(rng, list(range(na)), ALLY_SPAWN, mirror=False)
            self.pos[b, na:] = self._spawn(rng, list(range(na, len(self.unit_types))), ENEMY_SPAWN, mirror=True)
        self.hp[ids] = self.hp_max
        self.shield[ids] = self.shield_max
        self.cooldown[ids] = 0.0
        self.since_hit[ids] = engine.SHIELD_REGEN_DELAY
        self.alive[ids] = True
        self.order[ids] = engine.IDLE
        self.order[np.ix_(ids, np.arange(na, len(self.unit_types)))] = engine.ATTACK_MOVE
        self.target[ids] = -1
        self.last_action[ids] = -1
        self.steps[ids] = 0
        self.enemy_health[ids] = self.hp_max[na:] + self.shield_max[na:]
        self.enemy_death_counted[ids] = False
        self.ended[ids] = False
        return self.observe()

    def max_spawn_jitter(self) -> float:
        """The largest ``spawn_jitter`` that keeps every unit of both teams inside the pathable corridor."""
        na, margins = self.n_allies, []
        for units, (cx, cy) in ((range(na), ALLY_SPAWN), (range(na, len(self.unit_types)), ENEMY_SPAWN)):
            n, radius = len(units), self.radius[list(units)].max()
            side = math.ceil(math.sqrt(n))
            rows = math.ceil(n / side)
            spacing = 2.0 * radius + SPAWN_GAP
            half_x = (side - 1) / 2.0 * spacing + radius
            half_y = (rows - 1) / 2.0 * spacing + radius
            margins += [cx - half_x, engine.MAP_SIZE - cx - half_x,
                        cy - half_y - engine.CORRIDOR_Y_MIN, engine.CORRIDOR_Y_MAX - cy - half_y]
        return max(min(margins), 0.0)

    def _spawn(self, rng: np.random.Generator, units: list[int], centre: tuple[float, float],
               mirror: bool) -> np.ndarray:
        """Pack a team in a square grid around ``centre`` (rows spaced by the largest radius)."""
        n = len(units)
        side = math.ceil(math.sqrt(n))
        rows = math.ceil(n / side)
        spacing = 2.0 * self.radius[units].max() + SPAWN_GAP
        slots = np.array([((k % side) - (side - 1) / 2.0, (k // side) - (rows - 1) / 2.0) for k in range(n)])
        slots *= spacing
        if mirror:
            slots[:, 0] *= -1.0
        shift = rng.uniform(-self.spawn_jitter, self.spawn_jitter, 2) if self.spawn_jitter > 0 else np.zeros(2)
        order = rng.permutation(n) if self.spawn_shuffle else np.arange(n)
        return np.asarray(centre) + shift + slots[order]

    def observe(self) -> BatchObs:
        engine.observe(self.pos, self.hp, self.shield, self.cooldown, self.alive, self.last_action, self.n_allies,
                       self.hp_max, self.shield_max, self.max_cooldown, self.type_onehot, self.map.ally_shields,
                       self.map.enemy_shields, self._obs, self._state, self._mask)
        extras = self.entity_graph(self._obs) if self.graph_obs else {}
        return BatchObs(
            self._obs.copy(), self._state.copy(), self._mask.copy(), self.alive[:, : self.n_allies].copy(), extras
        )

    def step(self, actions: np.ndarray) -> BatchStep:
        actions, invalid = self._validate_actions(actions)
        U = len(self.unit_types)
        noise = np.stack([rng.random((engine.N_NOISE, engine.TICKS_PER_STEP, U)) for rng in self._rngs])
        update_order = np.argsort(noise[:, 0], axis=-1)
        jitter = np.ascontiguousarray(noise[:, 1])
        engine.apply_actions(actions, self.n_allies, self.pos, self.alive, self.order, self.order_target,
                             self.order_point)
        engine.advance(self.pos, self.hp, self.shield, self.cooldown, self.since_hit, self.alive, self.order,
                       self.order_target, self.order_point, self.target, update_order, jitter, self.n_allies, self.shield_max,
                       self.armor, self.damage, self.hits, self.bonus_damage, self.bonus_vs_armored,
                       self.is_armored, self.weapon_range, self.weapon_cooldown, self.speed, self.radius,
                       self.enemy_pursuit)
        self.last_action[:] = actions
        reward, terminated, won = self._battle_reward()
        self.steps += 1
        truncated = ~terminated & (self.steps >= self.episode_limit)
        self.ended |= terminated | truncated
        view = self.observe()
        na = self.n_allies
        info = {
            "battle_won": won,
            "dead_allies": (~self.alive[:, :na]).sum(1),
            "dead_enemies": (~self.alive[:, na:]).sum(1),
            "episode_length": self.steps.copy(),
            "invalid_actions": invalid,
        }
        return BatchStep(view.obs, view.state, view.action_mask, view.alive, view.extras, reward=reward,
                         terminated=terminated, truncated=truncated,
                         agent_rewards=np.repeat(reward[:, None], self.n_agents, 1), info=info)

    def _battle_reward(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """SMAC's shaped reward: damage dealt + 10 per kill + 200 for a win, scaled to ``reward_scale_rate``."""
        na = self.n_allies
        enemy_alive = self.alive[:, na:]
        health = self.hp[:, na:] + self.shield[:, na:]
        newly_dead = ~enemy_alive & ~self.enemy_death_counted
        damage = np.where(self.enemy_death_counted, 0.0,
                          np.where(enemy_alive, self.enemy_health - health, self.enemy_health))
        raw = np.abs(damage.sum(1) + KILL_REWARD * newly_dead.sum(1))
        self.enemy_death_counted |= ~enemy_alive
        self.enemy_health = np.where(enemy_alive, health, 0.0)
        allies_left = self.alive[:, :na].any(1)
        enemies_left = enemy_alive.any(1)
        won = allies_left & ~enemies_left
        raw += WIN_REWARD * won
        terminated = ~allies_left | ~enemies_left
        return (raw / (self.max_reward / self.reward_scale_rate)).astype(np.float32), terminated, won

    # -- input checks -----------------------------------------------------------------------------

    def _validate_actions(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Check shape, range and availability; return the actions to apply and the invalid count per world."""
        arr = np.asarray(actions)
        want = (self.num_worlds, self.n_agents)
        if arr.shape != want:
            raise ValueError(f"{self.map_name}: expected actions of shape {want} (worlds, agents), got {arr.shape}")
        arr = integer_actions(arr, prefix=f"{self.map_name}: ")
        if self.ended.any():
            b = int(np.flatnonzero(self.ended)[0])
            raise ValueError(f"{self.map_name}: world {b}'s episode has ended; call reset(world_ids=[{b}]) "
                             "before stepping it again")
        out_of_range = (arr < 0) | (arr >= self.n_actions)
        if out_of_range.any():
            b, i = map(int, np.argwhere(out_of_range)[0])
            raise ValueError(f"{self.map_name}: action {arr[b, i]} of agent {self.agent_names[i]} (world {b}) is "
                             f"outside [0, {self.n_actions})")
        ok = np.take_along_axis(self._mask, arr[..., None], axis=2)[..., 0]
        if self.invalid_actions == "ignore":
            return np.where(ok, arr, engine.NOOP), (~ok).sum(1)
        if not ok.all():
            b, i = map(int, np.argwhere(~ok)[0])
            raise ValueError(f"{self.map_name}: unavailable action for agent {self.agent_names[i]} (world {b}): "
                             f"{action_name(int(arr[b, i]))} ({arr[b, i]}) — {self._why_unavailable(b, i, int(arr[b, i]))}")
        return arr, np.zeros(self.num_worlds, np.int64)

    def _why_unavailable(self, b: int, i: int, a: int) -> str:
        if not self.alive[b, i]:
            return "the agent is dead, and a dead agent may only take the no-op (0)"
        x, y = self.pos[b, i]
        if a == engine.NOOP:
            return "the no-op is reserved for dead agents; use stop (1) to stand still"
        if a < engine.N_MOVE_ACTIONS:
            return f"the move would leave the pathable corridor (position x={x:.2f}, y={y:.2f})"
        u = self.n_allies + a - engine.N_MOVE_ACTIONS
        if not self.alive[b, u]:
            return f"enemy {a - engine.N_MOVE_ACTIONS} is dead"
        d = float(np.linalg.norm(self.pos[b, u] - self.pos[b, i]))
        return f"enemy {a - engine.N_MOVE_ACTIONS} is out of shooting range (distance {d:.2f} > {engine.SHOOT_RANGE})"

    # -- rendering --------------------------------------------------------------------------------

    def render(self, world: int = 0) -> np.ndarray:
        from graphmarl_envs.combat.render import render_world

        return render_world(self, world)
