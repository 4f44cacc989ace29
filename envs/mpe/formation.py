"""Formation tasks: agents take evenly spaced places on a line or on a regular polygon.

Both follow the marl_transfer / mpe2 scenarios (``simple_line``, ``simple_formation``): each step the
agents are matched one-to-one (Hungarian algorithm) to the target places, ``d_i`` is agent i's
matched distance, every agent receives the shared reward ``-mean(clip(d, 0, 2))``, and the task is
solved when every ``d_i < success_distance``. Agents collide with each other; landmarks are markers.

Each step's info holds ``mean_matched_distance`` (the mean ``d_i``) and ``centre_matched_distance``, what
the mean would be with every agent on the centre of the formation: a team that has collapsed onto the
centre (a local optimum of the shared reward, since no agent can take a place alone) reads the two equal.
"""

from __future__ import annotations


import numba
import numpy as np
from graphmarl_envs.mpe.base import MPEBatchedEnv
from graphmarl_envs.mpe.core import SLOT_OFFSET, SLOT_OWN_POS, SLOT_OWN_VEL, EntityTable, PhysicsParams
from graphmarl_envs.mpe.graph import GROUP_LANDMARK, GROUP_SELF, GROUP_TEAMMATE
from graphmarl_envs.mpe.matching import formation_errors

#: The formation tasks' extra info keys (module docstring).
FORMATION_INFO_KEYS = ("mean_matched_distance", "centre_matched_distance")

#: Longest line whose far end always fits in ``(-1, 1)^2`` from any start in ``[-0.25, 0.25]^2``.
MAX_LINE_LENGTH = 1.5


@numba.njit(cache=True)
def polygon_targets(pos: np.ndarray, n_agents: int, radius: float) -> np.ndarray:
    """``(B, N, 2)`` vertices of the regular N-gon around entity ``N`` (the landmark), anchored at the
    smallest polar angle in ``[0, 2pi)`` of any agent around it."""
    n_worlds = pos.shape[0]
    step = 2.0 * np.pi / n_agents
    out = np.empty((n_worlds, n_agents, 2))
    for b in range(n_worlds):
        cx, cy = pos[b, n_agents, 0], pos[b, n_agents, 1]
        theta_min = np.inf
        for i in range(n_agents):
            angle = np.arctan2(pos[b, i, 1] - cy, pos[b, i, 0] - cx)
            if angle < 0.0:
                angle += 2.0 * np.pi
            theta_min = min(theta_min, angle)
        for i in range(n_agents):
            theta = theta_min + i * step
            out[b, i, 0] = cx + radius * np.cos(theta)
            out[b, i, 1] = cy + radius * np.sin(theta)
    return out


def centre_distances(targets: np.ndarray) -> np.ndarray:
    """``(B,)`` mean distance of the ``(B, N, 2)`` targets from their centroid: the mean matched distance
    of a team all on the centre of its formation."""
    return np.linalg.norm(targets - targets.mean(axis=1, keepdims=True), axis=-1).mean(axis=1)


class FormationEnv(MPEBatchedEnv):
    """Shared machinery of the formation tasks: ``n_landmarks`` landmarks after the agents.

    :param num_worlds: worlds stepped together
    :param N: agents
    :param n_max: largest N the entity-graph view is padded for
    :param max_cycles: episode length limit
    :param agent_size: agent radius
    :param landmark_size: landmark radius
    :param success_distance: matched-distance threshold of success
    :param terminate_on_success: end the episode when solved
    :param graph_obs: compute the entity-graph view
    :param physics: world constants
    """

    n_landmarks: int
    #: clip of each matched distance in the reward
    reward_distance_clip = 2.0

    def __init__(
        self,
        num_worlds: int,
        N: int,
        n_max: int,
        max_cycles: int,
        agent_size: float,
        landmark_size: float,
        success_distance: float,
        terminate_on_success: bool,
        graph_obs: bool,
        physics: PhysicsParams | None,
    ) -> None:
        for name, value in (
            ("agent_size", agent_size),
            ("landmark_size", landmark_size),
            ("success_distance", success_distance),
        ):
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value}")
        self.agent_size = float(agent_size)
        self.landmark_size = float(landmark_size)
        self.success_distance = float(success_distance)
        super().__init__(num_worlds, N, n_max, max_cycles, terminate_on_success, graph_obs, physics)
        self._landmarks = slice(self.n_agents, self.n_agents + self.n_landmarks)

    def _entity_table(self) -> EntityTable:
        return EntityTable.build(
            [
                dict(count=self.n_agents, size=self.agent_size, movable=True, collide=True),
                dict(count=self.n_landmarks, size=self.landmark_size, movable=False, collide=False),
            ]
        )

    def _entity_colors(self) -> list[tuple[float, float, float]]:
        return [self.colors["agent"]] * self.n_agents + [self.colors["landmark"]] * self.n_landmarks

    def _observation_slots(self, agent: int) -> list[tuple[int, int]]:
        """mpe2 layout: own velocity and position, then the offsets of the landmarks."""
        landmarks = [(SLOT_OFFSET, self.n_agents + k) for k in range(self.n_landmarks)]
        return [(SLOT_OWN_VEL, 0), (SLOT_OWN_POS, 0)] + landmarks

    def _entity_block_sizes(self) -> dict[int, int]:
        return {GROUP_SELF: 1, GROUP_TEAMMATE: self.n_max - 1, GROUP_LANDMARK: self.n_landmarks}

    def _entity_members(self) -> list[dict[int, list[int]]]:
        n = self.n_agents
        landmarks = list(range(n, n + self.n_landmarks))
        return [
            {GROUP_SELF: [i], GROUP_TEAMMATE: [j for j in range(n) if j != i], GROUP_LANDMARK: landmarks}
            for i in range(n)
        ]

    def target_positions(self) -> np.ndarray:
        """``(B, N, 2)`` the places of the formation in each world."""
        raise NotImplementedError

    def _evaluate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        targets = self.target_positions()
        matched, clipped_mean = formation_errors(self.pos, targets, self.reward_distance_clip)
        reward = -clipped_mean
        success = (matched < self.success_distance).all(axis=1)
        agent_rewards = np.repeat(reward[:, None], self.n_agents, axis=1)
        return reward, agent_rewards, success, {
            "mean_matched_distance": matched.sum(axis=1) / self.n_agents,
            "centre_matched_distance": centre_distances(targets),
        }

    def _extra_info_keys(self) -> tuple[str, ...]:
        return FORMATION_INFO_KEYS


class LinearFormation(FormationEnv):
    """N agents spread evenly on the segment between two landmarks ``line_length`` apart.

    Landmark 0 starts in ``[-0.25, 0.25]^2``; landmark 1 lies ``line_length`` away in a random direction,
    turned by 5 degree steps until it is inside ``(-1, 1)^2``. The targets are
    ``landmark_0 + i * line_length / (N - 1) * direction``, ``i = 0..N-1`` (the ends sit on the
    landmarks). Flat observation (8): own velocity and position, offsets of the two landmarks.
    """

    metadata = {"render_modes": ["rgb_array"], "name": "linear_formation_v0"}
    n_landmarks = 2
    min_agents = 2

    def __init__(
        self,
        num_worlds: int = 1,
        N: int = 5,
        n_max: int = 15,
        max_cycles: int = 50,
        line_length: float = 1.25,
        agent_size: float = 0.03,
        landmark_size: float = 0.02,
        success_distance: float = 0.05,
        terminate_on_success: bool = True,
        graph_obs: bool = True,
        physics: PhysicsParams | None = None,
    ) -> None:
        if not 0 < line_length <= MAX_LINE_LENGTH:
            raise ValueError(
                f"line_length must lie in (0, {MAX_LINE_LENGTH}] to fit the arena, got {line_length}"
            )
        self.line_length = float(line_length)
        super().__init__(
            num_worlds,
            N,
            n_max,
            max_cycles,
            agent_size,
            landmark_size,
            success_distance,
            terminate_on_success,
            graph_obs,
            physics,
        )
        self.line_direction = np.zeros((self.num_worlds, 2))
        self._spacing = np.arange(self.n_agents) * (self.line_length / (self.n_agents - 1))

    def _reset_world(self, world: int, rng: np.random.Generator) -> None:
        # Same draws, in the same order, as mpe2's simple_line.
        n = self.n_agents
        self.pos[world, :n] = rng.uniform(-1.0, 1.0, (n, 2))
        start = rng.uniform(-0.25, 0.25, 2)
        theta = rng.uniform(0.0, 2.0 * np.pi)
        while True:
            direction = np.array([np.cos(theta), np.sin(theta)])
            end = start + self.line_length * direction
            if abs(end[0]) < 1.0 and abs(end[1]) < 1.0:
                break
            theta += np.radians(5.0)
        self.pos[world, n] = start
        self.pos[world, n + 1] = end
        self.line_direction[world] = direction

    def target_positions(self) -> np.ndarray:
        start = self.pos[:, self.n_agents]
        return start[:, None, :] + self._spacing[None, :, None] * self.line_direction[:, None, :]


class PolygonFormation(FormationEnv):
    """N agents on the vertices of a regular N-gon of radius ``radius`` centred on the landmark.

    The landmark starts in ``[-0.5, 0.5]^2``. Each step the polygon is anchored at the smallest polar
    angle (in ``[0, 2pi)``, around the landmark) of any agent, so it turns with the agents. Flat
    observation (6): own velocity and position, offset of the landmark.
    """

    metadata = {"render_modes": ["rgb_array"], "name": "polygon_formation_v0"}
    n_landmarks = 1
    min_agents = 3

    def __init__(
        self,
        num_worlds: int = 1,
        N: int = 4,
        n_max: int = 15,
        max_cycles: int = 50,
        radius: float = 0.5,
        agent_size: float = 0.05,
        landmark_size: float = 0.03,
        success_distance: float = 0.05,
        terminate_on_success: bool = True,
        graph_obs: bool = True,
        physics: PhysicsParams | None = None,
    ) -> None:
        if not radius > 0:
            raise ValueError(f"radius must be positive, got {radius}")
        self.radius = float(radius)
        super().__init__(
            num_worlds,
            N,
            n_max,
            max_cycles,
            agent_size,
            landmark_size,
            success_distance,
            terminate_on_success,
            graph_obs,
            physics,
        )

    def _reset_world(self, world: int, rng: np.random.Generator) -> None:
        # Same draws, in the same order, as mpe2's simple_formation.
        n = self.n_agents
        self.pos[world, :n] = rng.uniform(-1.0, 1.0, (n, 2))
        self.pos[world, n] = rng.uniform(-0.5, 0.5, 2)

    def target_positions(self) -> np.ndarray:
        return polygon_targets(self.pos, self.n_agents, self.radius)
