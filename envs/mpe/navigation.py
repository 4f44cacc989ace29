"""Cooperative navigation: N agents cover N landmarks without colliding (MPE ``simple_spread``)."""

from __future__ import annotations


import numba
import numpy as np

from graphmarl_envs.mpe.base import MPEBatchedEnv
from graphmarl_envs.mpe.core import (
    SLOT_OFFSET,
    SLOT_OWN_POS,
    SLOT_OWN_VEL,
    SLOT_ZERO,
    EntityTable,
    PhysicsParams,
)
from graphmarl_envs.mpe.graph import GROUP_LANDMARK, GROUP_SELF, GROUP_TEAMMATE
from graphmarl_envs.mpe.matching import matched_distances

SUCCESS_RULES = ("matched", "any")


@numba.njit(cache=True)
def navigation_terms(
    dist: np.ndarray, n_agents: int, collision_distance: float, cover_distance: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per world: the sum over landmarks of the nearest agent's distance, each agent's number of
    overlapping other agents, and the number of landmarks with an agent within ``cover_distance``.

    :param dist: ``(B, N, 2N)`` distances from each agent to the agents, then the landmarks
    """
    n_worlds = dist.shape[0]
    nearest_total = np.zeros(n_worlds)
    collisions = np.zeros((n_worlds, n_agents), dtype=np.int64)
    covered = np.zeros(n_worlds, dtype=np.int64)
    for b in range(n_worlds):
        for landmark in range(n_agents, 2 * n_agents):
            nearest = np.inf
            for i in range(n_agents):
                nearest = min(nearest, dist[b, i, landmark])
            nearest_total[b] += nearest
            if nearest < cover_distance:
                covered[b] += 1
        for i in range(n_agents):
            for j in range(n_agents):
                if j != i and dist[b, i, j] < collision_distance:
                    collisions[b, i] += 1
    return nearest_total, collisions, covered


class CooperativeNavigation(MPEBatchedEnv):
    """N agents, N landmarks in ``[-1, 1]^2``; agents collide with each other, landmarks are markers.

    * Flat observation (mpe2 ``simple_spread_v3`` layout, ``6N``): own velocity and position, landmark
      offsets, other agents' offsets, and the (always zero) communication slots of the silent agents.
    * Reward of agent i: ``(1 - local_ratio) * G + local_ratio * L_i``, with the global term
      ``G = -sum over landmarks of the distance to the nearest agent`` and the local term
      ``L_i = -(number of other agents overlapping agent i)``. The team reward is the mean over agents.
    * Success: ``success_rule="matched"`` (default, marl_transfer's rule) when the minimum-total one-to-one
      (Hungarian) matching of agents to landmarks has every distance below ``success_distance``, i.e.
      each agent sits on its own landmark; ``"any"`` (mpe2's rule) when every landmark has some agent
      within ``success_distance``.

    :param num_worlds: worlds stepped together
    :param N: agents (and landmarks)
    :param n_max: largest N the entity-graph view is padded for
    :param max_cycles: episode length limit
    :param local_ratio: weight of the local collision term
    :param agent_size: agent radius
    :param landmark_size: landmark radius
    :param success_distance: coverage threshold
    :param success_rule: ``"matched"`` or ``"any"``
    :param terminate_on_success: end the episode when solved
    :param graph_obs: compute the entity-graph view
    :param physics: world constants
    """

    metadata = {"render_modes": ["rgb_array"], "name": "cooperative_navigation_v0"}
    min_agents = 2

    def __init__(
        self,
        num_worlds: int = 1,
        N: int = 3,
        n_max: int = 15,
        max_cycles: int = 50,
        local_ratio: float = 0.5,
        agent_size: float = 0.15,
        landmark_size: float = 0.05,
        success_distance: float = 0.1,
        success_rule: str = "matched",
        terminate_on_success: bool = True,
        graph_obs: bool = True,
        physics: PhysicsParams | None = None,
    ) -> None:
        if not 0.0 <= local_ratio <= 1.0:
            raise ValueError(f"local_ratio must lie in [0, 1], got {local_ratio}")
        if success_rule not in SUCCESS_RULES:
            raise ValueError(f"success_rule must be one of {SUCCESS_RULES}, got {success_rule!r}")
        for name, value in (
            ("agent_size", agent_size),
            ("landmark_size", landmark_size),
            ("success_distance", success_distance),
        ):
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value}")
        self.local_ratio = float(local_ratio)
        self.agent_size = float(agent_size)
        self.landmark_size = float(landmark_size)
        self.success_distance = float(success_distance)
        self.success_rule = success_rule
        super().__init__(num_worlds, N, n_max, max_cycles, terminate_on_success, graph_obs, physics)

    def _entity_table(self) -> EntityTable:
        n = self.n_agents
        return EntityTable.build(
            [
                dict(count=n, size=self.agent_size, movable=True, collide=True),
                dict(count=n, size=self.landmark_size, movable=False, collide=False),
            ]
        )

    def _entity_colors(self) -> list[tuple[float, float, float]]:
        return [self.colors["agent"]] * self.n_agents + [self.colors["landmark"]] * self.n_agents

    def _observation_slots(self, agent: int) -> list[tuple[int, int]]:
        n = self.n_agents
        others = [j for j in range(n) if j != agent]
        landmarks = [(SLOT_OFFSET, landmark) for landmark in range(n, 2 * n)]
        # Silent agents: mpe2 keeps a zero communication slot per other agent.
        return (
            [(SLOT_OWN_VEL, 0), (SLOT_OWN_POS, 0)]
            + landmarks
            + [(SLOT_OFFSET, j) for j in others]
            + [(SLOT_ZERO, 0)] * (n - 1)
        )

    def _entity_block_sizes(self) -> dict[int, int]:
        return {GROUP_SELF: 1, GROUP_TEAMMATE: self.n_max - 1, GROUP_LANDMARK: self.n_max}

    def _entity_members(self) -> list[dict[int, list[int]]]:
        n = self.n_agents
        return [
            {
                GROUP_SELF: [i],
                GROUP_TEAMMATE: [j for j in range(n) if j != i],
                GROUP_LANDMARK: list(range(n, 2 * n)),
            }
            for i in range(n)
        ]

    def _reset_world(self, world: int, rng: np.random.Generator) -> None:
        # Same draws, in the same order, as mpe2's simple_spread: a seed gives both the same start.
        n = self.n_agents
        self.pos[world, :n] = rng.uniform(-1.0, 1.0, (n, 2))
        self.pos[world, n:] = rng.uniform(-1.0, 1.0, (n, 2))

    def _evaluate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        n = self.n_agents
        nearest_total, collisions, covered = navigation_terms(
            self.dist, n, 2.0 * self.agent_size, self.success_distance
        )
        agent_rewards = -(1.0 - self.local_ratio) * nearest_total[:, None] - self.local_ratio * collisions
        success = covered == n
        if self.success_rule == "matched" and success.any():
            # Full coverage is necessary for a one-to-one cover, so only those worlds need a matching.
            matched = matched_distances(self.dist[:, :, n:], np.flatnonzero(success))
            success = (matched < self.success_distance).all(axis=1)
        info = {"covered_landmarks": covered, "collisions": collisions.sum(axis=1) // 2}
        return agent_rewards.sum(axis=1) / n, agent_rewards, success, info

    def _extra_info_keys(self) -> tuple[str, ...]:
        return ("covered_landmarks", "collisions")
