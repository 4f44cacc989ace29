"""World-steps per second of the combat simulator, single world and batched, with random legal actions.

Usage::

    python benchmarks/bench_combat.py              # full table, written to benchmarks/results/combat_speed.md
    python benchmarks/bench_combat.py --quick      # a short run, printed only

Single-world speed is measured through the PettingZoo ``ParallelEnv`` (dict in, dicts out, as a user
steps it); batched speed through ``CombatBatch.step`` on ``(B, N)`` arrays. Each figure is the median of
``--repeats`` timed windows. Peak memory is the process's maximum resident set size after each map.
"""

from __future__ import annotations

import argparse
import platform
import resource
import statistics
import time
from pathlib import Path

import numpy as np

from graphmarl_envs import combat_v0
from graphmarl_envs.combat.batched import CombatBatch

from sb3_graphmarl.common.joint_layout import random_available_actions

MAPS = ["2s3z", "3s5z", "8m", "8m_vs_9m"]
BATCHES = [1, 16, 64, 256]


def time_parallel_env(map_name: str, seconds: float) -> float:
    env = combat_v0.parallel_env(map_name=map_name)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        actions = {a: int(random_available_actions(o["action_mask"], rng)) for a, o in obs.items() if a in env.agents}
        obs, *_ = env.step(actions)
        n += 1
        if not env.agents:
            obs, _ = env.reset()
    return n / (time.perf_counter() - t0)


def time_batched(map_name: str, num_worlds: int, seconds: float) -> float:
    env = CombatBatch(map_name, num_worlds=num_worlds)
    view = env.reset(seed=0)
    rng = np.random.default_rng(0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step = env.step(random_available_actions(view.action_mask, rng))
        n += 1
        done = np.flatnonzero(step.terminated | step.truncated)
        view = env.reset(world_ids=done) if done.size else step
    return n * num_worlds / (time.perf_counter() - t0)


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="short windows, no results file")
    parser.add_argument("--seconds", type=float, default=2.0, help="length of one timed window")
    parser.add_argument("--repeats", type=int, default=5, help="timed windows per figure (median reported)")
    args = parser.parse_args()
    seconds, repeats = (0.3, 1) if args.quick else (args.seconds, args.repeats)

    for m in MAPS:  # compile the kernels and warm caches before timing
        time_batched(m, 2, 0.05)
    header = "| map | ParallelEnv, 1 world | " + " | ".join(f"batched B={b}" for b in BATCHES) + " | peak RSS MB |"
    rows = [header, "|" + "---|" * (len(BATCHES) + 3)]
    for m in MAPS:
        single = statistics.median(time_parallel_env(m, seconds) for _ in range(repeats))
        batched = [statistics.median(time_batched(m, b, seconds) for _ in range(repeats)) for b in BATCHES]
        rows.append(f"| {m} | {single:,.0f} | " + " | ".join(f"{x:,.0f}" for x in batched) + f" | {peak_rss_mb():.0f} |")
        print(rows[-1], flush=True)
    table = "\n".join(rows)
    print(table)
    if not args.quick:
        out = Path(__file__).parent / "results" / "combat_speed.md"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(
            "# Combat simulator speed (world-steps/s, random legal actions, median of "
            f"{repeats} x {seconds:g} s)\n\n"
            f"Command: `python benchmarks/bench_combat.py`  \nMachine: {platform.processor() or platform.machine()}, "
            f"Python {platform.python_version()}, numpy {np.__version__}\n\n{table}\n"
        )
        print(f"written to {out}")


if __name__ == "__main__":
    main()
