"""Speed and memory of the value-decomposition algorithms on the combat simulator.

Measures, on the chosen device:

* the time of one update (``train(gradient_steps=1, batch_size=32)``; ``--batch-size 128`` is the
  calibrated profile's) of QMIX, DICG, GACG and G2ACG on 3s5z, after filling the replay with
  random-policy episodes (median of 5 calls);
* end-to-end training throughput (env steps per second, updates included) with 8 worlds, for the
  ``--throughput`` pairs of algorithm and map (default: QMIX on 8m, QMIX and G2ACG on 3s5z and 8m_vs_9m;
  median of 5 consecutive parts of one run each);
* replay memory: bytes per stored episode and the projection to a full 5000-episode 3s5z buffer,
  and the process's peak resident memory.

Usage::

    python benchmarks/bench_vd.py            # full run
    python benchmarks/bench_vd.py --quick    # a few seconds per item
    python benchmarks/bench_vd.py --device cuda --json benchmarks/results/vd_cuda.json
    python benchmarks/bench_vd.py --algorithms --throughput gacg:3s5z qmix:3s5z   # throughput only
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np
import torch as th

from sb3_graphmarl.adapters import make_joint_vec_env
from sb3_graphmarl.vd.algorithm import DICG, G2ACG, GACG, QMIX, ValueDecomposition

ALGORITHMS: dict[str, type[ValueDecomposition]] = {"qmix": QMIX, "dicg": DICG, "gacg": GACG, "g2acg": G2ACG}
#: (algorithm, map) pairs of the end-to-end training measurement by default.
DEFAULT_THROUGHPUT = (
    ("qmix", "8m"), ("qmix", "3s5z"), ("g2acg", "3s5z"), ("qmix", "8m_vs_9m"), ("g2acg", "8m_vs_9m")
)


def update_times(
    cls: type[ValueDecomposition], map_name: str, fill_steps: int, repeats: int, device: str, batch_size: int = 32
) -> dict:
    """Fill the replay without updates, then time single updates of ``batch_size`` episodes."""
    env = make_joint_vec_env(map_name, n_envs=4, seed=0)
    model = cls("GraphPolicy", env, seed=0, batch_size=batch_size, learning_starts=10**9, device=device)
    start = time.perf_counter()
    model.learn(total_timesteps=fill_steps)
    fill_seconds = time.perf_counter() - start
    model.train(gradient_steps=1, batch_size=batch_size)  # warm-up (allocations, lazy initialisation)
    times, cpu_times = [], []
    for _ in range(repeats):
        start, cpu_start = time.perf_counter(), time.process_time()
        model.train(gradient_steps=1, batch_size=batch_size)
        if device.startswith("cuda"):
            th.cuda.synchronize()
        times.append(time.perf_counter() - start)
        cpu_times.append(time.process_time() - cpu_start)
    buffer = model.replay_buffer
    return {
        "update_median_s": float(np.median(times)),
        "update_times_s": times,
        # Process CPU time: on a machine shared with other jobs it shows the work without the waiting.
        "update_cpu_median_s": float(np.median(cpu_times)),
        "episodes": buffer.size(),
        "longest_episode": max(episode.length for episode in buffer.episodes),
        "mean_episode_length": buffer.n_transitions / buffer.size(),
        "bytes_per_episode": buffer.nbytes / buffer.size(),
        "projected_5000_episode_buffer_gb": buffer.nbytes / buffer.size() * 5000 / 1e9,
        "fill_env_steps_per_s": fill_steps / fill_seconds,
    }


def training_throughput(
    cls: type[ValueDecomposition],
    map_name: str,
    n_envs: int,
    total_timesteps: int,
    segments: int,
    device: str,
) -> dict:
    """End-to-end training of ``cls`` (one update per round of ``n_envs`` finished episodes).

    The run is timed in ``segments`` consecutive parts; the median part is the reported rate, so one
    slow stretch of a noisy machine does not set the figure.
    """
    env = make_joint_vec_env(map_name, n_envs=n_envs, seed=0)
    model = cls("GraphPolicy", env, seed=0, batch_size=32, device=device)
    model.learn(total_timesteps=2_000)  # fills the first batch and compiles the simulator
    rates, cpu_rates = [], []
    steps_before = model.num_timesteps
    for _ in range(segments):
        start, cpu_start, segment_start = time.perf_counter(), time.process_time(), model.num_timesteps
        model.learn(total_timesteps=total_timesteps // segments, reset_num_timesteps=False)
        steps = model.num_timesteps - segment_start
        rates.append(steps / (time.perf_counter() - start))
        cpu_rates.append(steps / (time.process_time() - cpu_start))
    return {
        "env_steps_per_s": float(np.median(rates)),
        "env_steps_per_s_segments": rates,
        "env_steps_per_cpu_s": float(np.median(cpu_rates)),
        "updates": model._n_updates,
        "env_steps": model.num_timesteps - steps_before,
    }


def throughput_pair(text: str) -> tuple[str, str]:
    """Parse ``ALGO:MAP`` (e.g. ``g2acg:3s5z``)."""
    name, _, map_name = text.partition(":")
    if name not in ALGORITHMS or not map_name:
        raise argparse.ArgumentTypeError(f"expected ALGO:MAP with ALGO in {sorted(ALGORITHMS)}, got {text!r}")
    return name, map_name


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="small sizes: a few seconds per item")
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)"
    )
    parser.add_argument(
        "--algorithms",
        nargs="*",
        default=list(ALGORITHMS),
        choices=list(ALGORITHMS),
        help="algorithms of the update-time measurement (none: skip it)",
    )
    parser.add_argument(
        "--throughput",
        nargs="*",
        type=throughput_pair,
        default=list(DEFAULT_THROUGHPUT),
        metavar="ALGO:MAP",
        help="algorithm:map pairs of the end-to-end training measurement with 8 worlds (none: skip it)",
    )
    parser.add_argument("--batch-size", type=int, default=32, help="episodes per update of the update-time measurement")
    parser.add_argument("--json", default=None, help="write the results to this file")
    args = parser.parse_args()
    if args.threads:
        th.set_num_threads(args.threads)
    repeats, train_steps = (3, 6_000) if args.quick else (5, 40_000)
    fill_steps = 150 * max(40, args.batch_size)  # enough random-policy episodes (about 60 steps each) for a batch
    results: dict = {"device": args.device, "threads": th.get_num_threads(), "updates_3s5z": {}}
    for name in args.algorithms:
        results["updates_3s5z"][name] = update_times(
            ALGORITHMS[name], "3s5z", fill_steps, repeats, args.device, args.batch_size
        )
        row = results["updates_3s5z"][name]
        print(
            f"{name:6s} 3s5z update (batch {args.batch_size}, longest episode {row['longest_episode']}): "
            f"median {row['update_median_s'] * 1e3:.0f} ms wall, "
            f"{row['update_cpu_median_s'] * 1e3:.0f} ms CPU; "
            f"{row['bytes_per_episode'] / 1e3:.0f} kB/episode "
            f"-> {row['projected_5000_episode_buffer_gb']:.2f} GB for 5000 episodes"
        )
    if "qmix" in results["updates_3s5z"]:
        base = results["updates_3s5z"]["qmix"]["update_median_s"]
        for row in results["updates_3s5z"].values():
            row["relative_to_qmix"] = row["update_median_s"] / base
        print(
            "update time relative to QMIX:",
            {k: round(v["relative_to_qmix"], 2) for k, v in results["updates_3s5z"].items()},
        )
    results["training_8_worlds"] = {}
    for name, map_name in args.throughput:
        row = training_throughput(ALGORITHMS[name], map_name, 8, train_steps, repeats, args.device)
        results["training_8_worlds"][f"{name}:{map_name}"] = row
        print(
            f"{name.upper()} end-to-end training on {map_name}, 8 worlds: "
            f"{row['env_steps_per_s']:.0f} env steps/s ({row['env_steps_per_cpu_s']:.0f} per CPU second)"
        )
    results["peak_rss_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    print(f"peak resident memory: {results['peak_rss_gb']:.2f} GB")
    if args.json:
        with open(args.json, "w") as file:
            json.dump(results, file, indent=2)


if __name__ == "__main__":
    main()
