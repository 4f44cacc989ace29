"""Scripted battles on our combat simulator and on SMAClite, side by side: is our simulator as hard?

SMAClite (uoe-agents/smaclite) is an independent NumPy re-implementation of SMAC with ORCA collision
avoidance and SC2's unit data. The same scripted team plays the same map on both simulators, through
the same SMAC action interface (0 no-op, 1 stop, 2-5 move N/S/E/W, 6 + j attack enemy j), and the
script prints win rate (with a 95% Wilson interval), mean episode length and mean return. Policies:

- ``random``: uniform over the available actions;
- ``focus-fire``: attack the attackable enemy with the least health, otherwise walk east/west towards
  the nearest enemy (the rule of ``python -m graphmarl_envs.combat --policy focus-fire``);
- ``heuristic``: SMAC's heuristic baseline, each unit picks the closest living enemy and keeps it until
  it dies, attacking it when it is in range and walking towards it otherwise.

Maps shared by both: 2s3z and 3s5z (and 8m, made from SMAClite's 10m_vs_11m scenario with 8 marines a
side). Episode limits are SMAC's (120, 150, 120), a time-out counting as a loss on both.

SMAClite is not a dependency of the package; install it beside it first::

    pip install scikit-learn rtree
    pip install --no-deps git+https://github.com/uoe-agents/smaclite   # or a local clone

Usage::

    python benchmarks/cross_check_smaclite.py --maps 2s3z 3s5z 8m --episodes 100 --out results.md
    python benchmarks/cross_check_smaclite.py --simulators ours ours-shuffled --episodes 200   # no SMAClite
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graphmarl_envs.combat import engine
from graphmarl_envs.combat.batched import CombatBatch

LIMITS = {"2s3z": 120, "3s5z": 150, "8m": 120}
MOVES = {engine.NORTH: (0.0, 1.0), engine.SOUTH: (0.0, -1.0), engine.EAST: (1.0, 0.0), engine.WEST: (-1.0, 0.0)}


@dataclass
class View:
    """What a scripted team sees of one battle, with SMAC's unit indices."""

    ally_pos: np.ndarray  # (n_allies, 2)
    ally_alive: np.ndarray  # (n_allies,)
    enemy_pos: np.ndarray  # (n_enemies, 2)
    enemy_health: np.ndarray  # (n_enemies,) hit points plus shield
    enemy_alive: np.ndarray  # (n_enemies,)
    avail: np.ndarray  # (n_allies, n_actions), SMAC's action mask


def walk_towards(view: View, agent: int, point: np.ndarray) -> int:
    """The available move action that best points from ``agent`` at ``point`` (stop when none does)."""
    delta = point - view.ally_pos[agent]
    scores = {a: float(np.dot(delta, d)) for a, d in MOVES.items() if view.avail[agent, a]}
    best = max(scores, key=scores.get, default=None)
    return engine.STOP if best is None or scores[best] <= 0 else best


class RandomTeam:
    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def act(self, view: View) -> list[int]:
        return [int(self.rng.choice(np.flatnonzero(row))) for row in view.avail]


class FocusFireTeam:
    def __init__(self, rng: np.random.Generator) -> None:
        pass

    def act(self, view: View) -> list[int]:
        actions = []
        for i, row in enumerate(view.avail):
            if not view.ally_alive[i]:
                actions.append(engine.NOOP)
                continue
            attackable = row[engine.N_MOVE_ACTIONS:].astype(bool)
            if attackable.any():
                actions.append(engine.N_MOVE_ACTIONS + int(np.where(attackable, view.enemy_health, np.inf).argmin()))
                continue
            nearest_x = view.enemy_pos[view.enemy_alive, 0].min(initial=32.0)
            move = engine.EAST if view.ally_pos[i, 0] < nearest_x else engine.WEST
            actions.append(move if row[move] else engine.STOP)
        return actions


class HeuristicTeam:
    """SMAC's heuristic: closest living enemy, kept until it dies."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.targets: dict[int, int] = {}

    def act(self, view: View) -> list[int]:
        actions = []
        for i, row in enumerate(view.avail):
            if not view.ally_alive[i]:
                actions.append(engine.NOOP)
                continue
            target = self.targets.get(i)
            if target is None or not view.enemy_alive[target]:
                distance = np.linalg.norm(view.enemy_pos - view.ally_pos[i], axis=1)
                target = self.targets[i] = int(np.where(view.enemy_alive, distance, np.inf).argmin())
            if row[engine.N_MOVE_ACTIONS + target]:
                actions.append(engine.N_MOVE_ACTIONS + target)
            else:
                actions.append(walk_towards(view, i, view.enemy_pos[target]))
        return actions


POLICIES: dict[str, Callable[[np.random.Generator], object]] = {
    "random": RandomTeam, "focus-fire": FocusFireTeam, "heuristic": HeuristicTeam,
}


def play_ours(
    map_name: str, policy: str, episodes: int, seed: int, spawn_shuffle: bool = False
) -> list[tuple[bool, int, float]]:
    """``(won, length, return)`` of each episode on our simulator (one world, SMAC's limit).

    :param spawn_shuffle: the env's option (True: each battle shuffles the units over the spawn grid)
    """
    env = CombatBatch(map_name, num_worlds=1, spawn_shuffle=spawn_shuffle)
    na = env.n_allies
    rng = np.random.default_rng(seed)
    results = []
    for episode in range(episodes):
        team = POLICIES[policy](rng)
        obs = env.reset(seed=seed + episode)
        total, mask = 0.0, obs.action_mask[0]
        while True:
            view = View(
                env.pos[0, :na], env.alive[0, :na], env.pos[0, na:],
                env.hp[0, na:] + env.shield[0, na:], env.alive[0, na:], mask,
            )
            step = env.step(np.asarray(team.act(view))[None])
            total += float(step.reward[0])
            mask = step.action_mask[0]
            if step.terminated[0] or step.truncated[0]:
                results.append((bool(step.info["battle_won"][0]), int(step.info["episode_length"][0]), total))
                break
    return results


def smaclite_env(map_name: str):
    """SMAClite's env for ``map_name``; 8m is its 10m_vs_11m scenario with 8 marines a side."""
    import gymnasium as gym
    import smaclite  # noqa: F401  (registers the envs)

    if map_name != "8m":
        return gym.make(f"smaclite/{map_name}-v0").unwrapped
    source = Path(smaclite.__file__).parent / "env" / "maps" / "smaclite_maps" / "10m_vs_11m.json"
    scenario = json.loads(source.read_text())
    scenario.update(name="8m", num_allied_units=8, num_enemy_units=8)
    scenario["groups"][0]["units"] = {"MARINE": 8}
    scenario["groups"][1]["units"] = {"MARINE": 8}
    path = Path(tempfile.mkdtemp()) / "8m.json"
    path.write_text(json.dumps(scenario))
    from smaclite.env import SMACliteEnv

    return SMACliteEnv(map_file=str(path))


def play_smaclite(map_name: str, policy: str, episodes: int, seed: int) -> list[tuple[bool, int, float]]:
    """``(won, length, return)`` of each episode on SMAClite, cut at SMAC's limit (a loss)."""
    env = smaclite_env(map_name)
    rng = np.random.default_rng(seed)
    n_a, n_e = env.n_agents, env.n_enemies
    results = []
    for episode in range(episodes):
        team = POLICIES[policy](rng)
        env.reset(seed=seed + episode)
        total, length, won = 0.0, 0, False
        while length < LIMITS[map_name]:
            ally_pos, ally_alive = np.zeros((n_a, 2)), np.zeros(n_a, bool)
            for i, unit in env.agents.items():
                ally_pos[i], ally_alive[i] = unit.pos, True
            enemy_pos, enemy_health, enemy_alive = np.zeros((n_e, 2)), np.zeros(n_e), np.zeros(n_e, bool)
            for j, unit in env.enemies.items():
                enemy_pos[j], enemy_health[j], enemy_alive[j] = unit.pos, unit.hp + unit.shield, True
            avail = np.asarray(env.get_avail_actions())
            _, reward, done, _, info = env.step([int(a) for a in team.act(View(ally_pos, ally_alive, enemy_pos, enemy_health, enemy_alive, avail))])
            total += float(reward)
            length += 1
            if done:
                won = bool(info.get("battle_won", False)) and len(env.agents) > 0
                break
        results.append((won, length, total))
    return results


def wilson(wins: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a win rate."""
    if n == 0:
        return (math.nan, math.nan)
    p = wins / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (centre - half, centre + half)


SIMULATORS: dict[str, Callable[[str, str, int, int], list[tuple[bool, int, float]]]] = {
    "ours": play_ours,
    "ours-shuffled": lambda map_name, policy, episodes, seed: play_ours(map_name, policy, episodes, seed, True),
    "smaclite": play_smaclite,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", nargs="+", default=["2s3z", "3s5z", "8m"], choices=sorted(LIMITS))
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=list(POLICIES))
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--simulators", nargs="+", default=list(SIMULATORS), choices=list(SIMULATORS),
        help="ours (the fixed formation of SMAC and SMAClite), ours-shuffled (spawn_shuffle=True), smaclite",
    )
    parser.add_argument("--out", type=Path, help="also write the table (Markdown) here")
    args = parser.parse_args()
    rows = ["| map | policy | simulator | episodes | win rate [95% CI] | mean length | mean return | s |",
            "|---|---|---|---|---|---|---|---|"]
    for map_name in args.maps:
        for policy in args.policies:
            for simulator in args.simulators:
                play = SIMULATORS[simulator]
                t0 = time.perf_counter()
                results = play(map_name, policy, args.episodes, args.seed)
                won = [r[0] for r in results]
                low, high = wilson(sum(won), len(won))
                rows.append(
                    f"| {map_name} | {policy} | {simulator} | {len(won)} | {np.mean(won):.2f} [{low:.2f}, {high:.2f}] "
                    f"| {np.mean([r[1] for r in results]):.1f} | {np.mean([r[2] for r in results]):.2f} "
                    f"| {time.perf_counter() - t0:.0f} |"
                )
                print(rows[-1], flush=True)
    if args.out:
        args.out.write_text("\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
