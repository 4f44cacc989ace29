"""Confronting pursuit: a team of pursuers chases faster prey among obstacles (MPE ``simple_tag``)."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from graphmarl_envs.checks import check_int
from graphmarl_envs.mpe.base import MPEBatchedEnv
from graphmarl_envs.mpe.core import (
    ACTION_DIRECTIONS,
    N_ACTIONS,
    SLOT_OFFSET,
    SLOT_OWN_POS,
    SLOT_OWN_VEL,
    SLOT_VELOCITY,
    EntityTable,
    PhysicsParams,
)
from graphmarl_envs.mpe.graph import GROUP_OBSTACLE, GROUP_OPPONENT, GROUP_SELF, GROUP_TEAMMATE

PREY_POLICIES = ("scripted", "learning")
CATCH_MODES = ("first_touch", "simultaneous")


def boundary_penalty(coordinate: np.ndarray) -> np.ndarray:
    """MPE's penalty for a prey leaving the arena, per axis: 0 inside 0.9, linear to 1, then exponential."""
    x = np.abs(coordinate)
    return np.where(
        x < 0.9, 0.0, np.where(x < 1.0, (x - 0.9) * 10.0, np.minimum(np.exp(2.0 * x - 2.0), 10.0))
    )


@numba.njit(cache=True)
def flee_actions(
    pos: np.ndarray, n_pursuers: int, n_prey: int, inactive: np.ndarray, wall_margin: float, noop: int
) -> np.ndarray:
    """``(B, P)`` actions of scripted prey: flee the pursuers, nearer ones weighing more, and bend away
    from the walls of ``[-1, 1]^2`` inside ``wall_margin`` of them; caught prey take ``noop``.

    The flee direction is the sum over pursuers of ``(q - p) / |q - p|^2``, normalised; within the
    margin of a wall, ``2 * depth`` (depth 0 to 1 at the wall) is pushed back toward the centre. The
    action is the move whose direction is closest to the result.
    """
    n_worlds = pos.shape[0]
    actions = np.empty((n_worlds, n_prey), dtype=np.int64)
    for b in range(n_worlds):
        for k in range(n_prey):
            q = n_pursuers + k
            if inactive[b, q]:
                actions[b, k] = noop
                continue
            fx = 0.0
            fy = 0.0
            for p in range(n_pursuers):
                dx = pos[b, q, 0] - pos[b, p, 0]
                dy = pos[b, q, 1] - pos[b, p, 1]
                dist_sq = max(dx * dx + dy * dy, 1e-6)
                fx += dx / dist_sq
                fy += dy / dist_sq
            norm = max(np.sqrt(fx * fx + fy * fy), 1e-9)
            direction = np.array([fx / norm, fy / norm])
            for axis in range(2):
                x = pos[b, q, axis]
                depth = (abs(x) - (1.0 - wall_margin)) / wall_margin
                if depth > 0.0:
                    direction[axis] -= 2.0 * depth * (1.0 if x > 0.0 else -1.0)
            best, best_score = 1, -np.inf
            for action in range(1, N_ACTIONS):
                score = (
                    direction[0] * ACTION_DIRECTIONS[action, 0] + direction[1] * ACTION_DIRECTIONS[action, 1]
                )
                if score > best_score:
                    best, best_score = action, score
            actions[b, k] = best
    return actions


class ConfrontingPursuit(MPEBatchedEnv):
    """N pursuers against ``n_prey`` prey, with ``n_obstacles`` static obstacles; arena about ``[-1, 1]^2``.

    Pursuers (radius 0.075, accel 3, top speed 1.0) are slower than prey (radius 0.05, accel 4, top
    speed 1.3); obstacles (radius 0.2) block everyone. Agents start in ``[-1, 1]^2``, obstacles in
    ``[-0.9, 0.9]^2``.

    * **Catching** (``catch_mode``): ``"first_touch"`` (default) catches a prey the first time a pursuer
      touches it; a caught prey freezes, stops colliding and is marked ``inactive`` in the entity
      graph, and the task is solved once every prey is caught. ``"simultaneous"`` is mpe2's rule: prey
      are never removed and the task is solved on a step where every prey touches a pursuer.
    * **Prey** (``prey_policy``): ``"scripted"`` (default) prey flee by a fixed rule and are not agents;
      ``"learning"`` prey are agents too (slots after the pursuers, named ``prey_j``). A caught learning
      prey leaves the episode: ``alive`` turns False and it must take the no-op 0.
    * **Rewards**: the pursuers share ``catch_reward`` per pursuer-prey contact with a prey still in
      play (a one-off bonus per catch under ``"first_touch"``), minus ``distance_shaping`` times the sum
      over pursuers of the distance to the nearest prey in play. A learning prey gets
      ``-catch_reward`` per pursuer touching it and MPE's boundary penalty. The team reward (``reward``)
      is the pursuers' reward; ``agent_rewards`` holds each slot's own reward.
    * **Flat observation** (mpe2 ``simple_tag_v3`` layout): own velocity and position, obstacle
      offsets, offsets of all other agents (pursuers then prey), velocities of the other prey. Prey
      rows are zero-padded to the pursuers' length.

    :param num_worlds: worlds stepped together
    :param N: pursuers
    :param n_prey: prey
    :param n_obstacles: obstacles
    :param n_max: largest number of pursuers the entity-graph view is padded for
    :param max_cycles: episode length limit
    :param prey_policy: ``"scripted"`` or ``"learning"``
    :param catch_mode: ``"first_touch"`` or ``"simultaneous"``
    :param catch_reward: reward per pursuer-prey contact
    :param distance_shaping: weight of the pursuers' distance penalty (0 = MPE's sparse reward)
    :param terminate_on_success: end the episode when solved
    :param graph_obs: compute the entity-graph view
    :param physics: world constants
    """

    metadata = {"render_modes": ["rgb_array"], "name": "confronting_pursuit_v0"}
    min_agents = 1
    pursuer = dict(size=0.075, accel=3.0, max_speed=1.0)
    prey = dict(size=0.05, accel=4.0, max_speed=1.3)
    obstacle_size = 0.2
    #: prey flee directions within this distance of a wall bend away from it
    wall_margin = 0.3

    def __init__(
        self,
        num_worlds: int = 1,
        N: int = 3,
        n_prey: int = 2,
        n_obstacles: int = 2,
        n_max: int = 15,
        max_cycles: int = 50,
        prey_policy: str = "scripted",
        catch_mode: str = "first_touch",
        catch_reward: float = 10.0,
        distance_shaping: float = 0.0,
        terminate_on_success: bool = True,
        graph_obs: bool = True,
        physics: PhysicsParams | None = None,
    ) -> None:
        if prey_policy not in PREY_POLICIES:
            raise ValueError(f"prey_policy must be one of {PREY_POLICIES}, got {prey_policy!r}")
        if catch_mode not in CATCH_MODES:
            raise ValueError(f"catch_mode must be one of {CATCH_MODES}, got {catch_mode!r}")
        if distance_shaping < 0:
            raise ValueError(f"distance_shaping must be >= 0, got {distance_shaping}")
        self.prey_policy = prey_policy
        self.catch_mode = catch_mode
        self.n_prey = check_int("n_prey", n_prey, 1)
        self.n_obstacles = check_int("n_obstacles", n_obstacles, 0)
        self.catch_reward = float(catch_reward)
        self.distance_shaping = float(distance_shaping)
        super().__init__(num_worlds, N, n_max, max_cycles, terminate_on_success, graph_obs, physics)
        n, p = self.n_pursuers, self.n_prey
        self._prey = slice(n, n + p)
        self._obstacles = slice(n + p, n + p + self.n_obstacles)
        self._catch_distance = self.pursuer["size"] + self.prey["size"]
        self._contacts = np.zeros((self.num_worlds, n, p), dtype=bool)
        self._newly_caught = np.zeros((self.num_worlds, p), dtype=bool)

    def _check_team_size(self, n_agents: Any) -> int:
        self.n_pursuers = super()._check_team_size(n_agents)
        return self.n_pursuers + (self.n_prey if self.prey_policy == "learning" else 0)

    def _entity_table(self) -> EntityTable:
        return EntityTable.build(
            [
                dict(count=self.n_pursuers, movable=True, collide=True, **self.pursuer),
                dict(count=self.n_prey, movable=True, collide=True, **self.prey),
                dict(count=self.n_obstacles, size=self.obstacle_size, movable=False, collide=True),
            ]
        )

    def _entity_colors(self) -> list[tuple[float, float, float]]:
        c = self.colors
        return (
            [c["pursuer"]] * self.n_pursuers + [c["prey"]] * self.n_prey + [c["obstacle"]] * self.n_obstacles
        )

    def _agent_names(self) -> list[str]:
        names = [f"pursuer_{i}" for i in range(self.n_pursuers)]
        return names + [f"prey_{j}" for j in range(self.n_agents - self.n_pursuers)]

    def _observation_slots(self, agent: int) -> list[tuple[int, int]]:
        n_world_agents = self.n_pursuers + self.n_prey
        obstacles = [(SLOT_OFFSET, n_world_agents + o) for o in range(self.n_obstacles)]
        others = [(SLOT_OFFSET, j) for j in range(n_world_agents) if j != agent]
        prey_velocities = [(SLOT_VELOCITY, j) for j in range(self.n_pursuers, n_world_agents) if j != agent]
        return [(SLOT_OWN_VEL, 0), (SLOT_OWN_POS, 0)] + obstacles + others + prey_velocities

    def _entity_block_sizes(self) -> dict[int, int]:
        learning = self.prey_policy == "learning"
        return {
            GROUP_SELF: 1,
            GROUP_TEAMMATE: max(self.n_max - 1, self.n_prey - 1) if learning else self.n_max - 1,
            GROUP_OPPONENT: max(self.n_prey, self.n_max) if learning else self.n_prey,
            GROUP_OBSTACLE: self.n_obstacles,
        }

    def _entity_members(self) -> list[dict[int, list[int]]]:
        n, p = self.n_pursuers, self.n_prey
        pursuers, prey = list(range(n)), list(range(n, n + p))
        obstacles = list(range(n + p, n + p + self.n_obstacles))
        members = []
        for agent in range(self.n_agents):
            team, opponents = (pursuers, prey) if agent < n else (prey, pursuers)
            members.append(
                {
                    GROUP_SELF: [agent],
                    GROUP_TEAMMATE: [j for j in team if j != agent],
                    GROUP_OPPONENT: opponents,
                    GROUP_OBSTACLE: obstacles,
                }
            )
        return members

    def _reset_world(self, world: int, rng: np.random.Generator) -> None:
        # Same draws, in the same order, as mpe2's simple_tag (pursuers = its adversaries).
        n_world_agents = self.n_pursuers + self.n_prey
        self.pos[world, :n_world_agents] = rng.uniform(-1.0, 1.0, (n_world_agents, 2))
        self.pos[world, n_world_agents:] = rng.uniform(-0.9, 0.9, (self.n_obstacles, 2))

    def _scripted_actions(self) -> np.ndarray:
        return flee_actions(
            self.pos, self.n_pursuers, self.n_prey, self.inactive, self.wall_margin, self.noop_action
        )

    def _after_physics(self) -> None:
        in_play = ~self.inactive[:, self._prey]
        self._contacts = (self.dist[:, : self.n_pursuers, self._prey] < self._catch_distance) & in_play[
            :, None, :
        ]
        if self.catch_mode != "first_touch":
            return
        self._newly_caught = self._contacts.any(axis=1)
        if self._newly_caught.any():
            caught = np.zeros_like(self.inactive)
            caught[:, self._prey] = self._newly_caught
            self.inactive |= caught
            self.movable &= ~caught
            self.colliding &= ~caught
            self.vel[caught] = 0.0
            if self.prey_policy == "learning":
                self.alive[:, self.n_pursuers :] &= ~self._newly_caught

    def _evaluate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        n = self.n_pursuers
        contacts = self._contacts
        pursuer_reward = self.catch_reward * contacts.sum(axis=(1, 2)).astype(np.float64)
        in_play = ~self.inactive[:, self._prey]
        if self.distance_shaping > 0 and in_play.any():
            to_prey = np.where(in_play[:, None, :], self.dist[:, :n, self._prey], np.inf).min(axis=2)
            pursuer_reward -= self.distance_shaping * np.where(np.isfinite(to_prey), to_prey, 0.0).sum(axis=1)
        agent_rewards = np.empty((self.num_worlds, self.n_agents))
        agent_rewards[:, :n] = pursuer_reward[:, None]
        if self.prey_policy == "learning":
            touched_by = contacts.sum(axis=1)
            out_of_bounds = boundary_penalty(self.pos[:, self._prey]).sum(axis=-1)
            prey_reward = -self.catch_reward * touched_by - out_of_bounds
            # A prey caught before this step is out of the episode and earns nothing.
            was_in_play = in_play | self._newly_caught if self.catch_mode == "first_touch" else in_play
            agent_rewards[:, n:] = np.where(was_in_play, prey_reward, 0.0)
        if self.catch_mode == "first_touch":
            caught = ~in_play
            success = caught.all(axis=1)
        else:
            caught = contacts.any(axis=1)
            success = caught.all(axis=1)
        return pursuer_reward, agent_rewards, success, {"prey_caught": caught.sum(axis=1)}

    def _extra_info_keys(self) -> tuple[str, ...]:
        return ("prey_caught",)
