"""Value estimates against realised returns, and episode lengths, over a value-decomposition run.

``python benchmarks/training_diagnostics.py TRAIN_LOG [TRAIN_LOG ...] --out PREFIX`` reads the SB3 logger
tables of ``zoo train`` logs (``<log folder>/seed_<s>/<algo>/<env>.train.log``, or a record's
``.train.log.gz``) and plots, against env
steps: the mean Q of the taken actions (``train/q_taken_mean``) and of the targets
(``train/target_mean``) beside the mean return of the training episodes (``rollout/ep_rew_mean``, the
realised, undiscounted team return), and the training episodes' mean length (``rollout/ep_len_mean``),
with the time-out limit where one is given (curves are means over 200 equal spans of steps). A value estimate that keeps rising while the realised return
falls is the overestimation drift of a run that bootstraps what it should not; episodes that grow to the
limit are a team that learned to stall. Writes ``<PREFIX>.png`` and ``<PREFIX>.csv`` (one row per table).
"""

from __future__ import annotations

import argparse
import csv
import os
import re

import numpy as np

from sb3_graphmarl.zoo.benchmark import open_train_log

_ROW = re.compile(r"^\|\s+([a-z_]+)\s+\|\s+(-?[0-9.e+-]+)\s+\|")
KEYS = ("total_timesteps", "q_taken_mean", "target_mean", "ep_rew_mean", "ep_len_mean")


def read_tables(train_log: str) -> dict[str, np.ndarray]:
    """The last value of each of :data:`KEYS` at every logger table that has a step count, by steps."""
    rows: list[dict[str, float]] = []
    current: dict[str, float] = {}
    with open_train_log(train_log) as handle:
        for line in handle:
            if line.startswith("-----") and current:
                if "total_timesteps" in current:
                    rows.append(current)
                current = {}
                continue
            match = _ROW.match(line)
            if match and match.group(1) in KEYS:
                current[match.group(1)] = float(match.group(2))
    series = {key: np.full(len(rows), np.nan) for key in KEYS}
    for index, row in enumerate(rows):
        for key, value in row.items():
            series[key][index] = value
    # the value estimates appear only in tables of update steps: carry each forward to the next table
    for key in ("q_taken_mean", "target_mean"):
        values = series[key]
        for index in range(1, len(values)):
            if np.isnan(values[index]):
                values[index] = values[index - 1]
    return series


def binned(steps: np.ndarray, values: np.ndarray, bins: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Means of ``values`` over ``bins`` equal spans of ``steps`` (for readable curves of dense logs)."""
    keep = ~np.isnan(values)
    steps, values = steps[keep], values[keep]
    if len(steps) <= bins:
        return steps, values
    edges = np.linspace(steps.min(), steps.max(), bins + 1)
    index = np.clip(np.digitize(steps, edges) - 1, 0, bins - 1)
    filled = np.bincount(index, minlength=bins) > 0
    centres = (edges[:-1] + edges[1:]) / 2
    means = np.bincount(index, weights=values, minlength=bins) / np.maximum(np.bincount(index, minlength=bins), 1)
    return centres[filled], means[filled]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("train_logs", nargs="+")
    parser.add_argument("--limit", type=float, help="episode time-out limit to draw on the length panel")
    parser.add_argument("--out", required=True, help="stem of the .png and .csv outputs")
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (values_ax, length_ax) = plt.subplots(1, 2, figsize=(11, 4))
    with open(f"{args.out}.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["run", *KEYS])
        for train_log in args.train_logs:
            name = os.path.basename(train_log).removesuffix(".gz").removesuffix(".train.log")
            series = read_tables(train_log)
            steps = series["total_timesteps"]
            for row in zip(*(series[key] for key in KEYS)):
                writer.writerow([name, *row])
            line = values_ax.plot(*binned(steps, series["ep_rew_mean"]), label=f"{name}: training return")[0]
            values_ax.plot(
                *binned(steps, series["q_taken_mean"]), "--", color=line.get_color(), label=f"{name}: Q of taken actions"
            )
            length_ax.plot(*binned(steps, series["ep_len_mean"]), color=line.get_color(), label=name)
    if args.limit:
        length_ax.axhline(args.limit, color="grey", linestyle=":", label="time-out limit")
    values_ax.set(xlabel="env steps", ylabel="team return / value", title="value estimates vs realised returns")
    length_ax.set(xlabel="env steps", ylabel="training episode length", title="episode length", ylim=(0, None))
    for ax in (values_ax, length_ax):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(f"{args.out}.png", dpi=110)


if __name__ == "__main__":
    main()
