"""The QMIX calibration table and the profiles' learning per CPU-hour, from the runs of ``smac_calibration``.

``python benchmarks/calibration_report.py LOG_FOLDER [LOG_FOLDER ...] --out benchmarks/results/smac_calibration/report``
reads every run under the log folders (``seed_<s>/<algo>/<env>_<k>/evaluations.npz``, finished or still
going) and the training log beside it (``seed_<s>/<algo>/<env>.train.log``, or ``.train.log.gz`` in a
``benchmark --record`` folder, whose logger tables give the
wall time of each step count), and writes:

* ``<out>.md`` / ``<out>.csv``: one row per run: algorithm, profile, map, seed, steps reached, final and
  best test win rate, first steps at 50% and 80% test wins, the map's target
  (:data:`~sb3_graphmarl.zoo.benchmark.CALIBRATION_TARGETS`), the first step at it and whether the final
  test meets it (``met``; ``missed`` once the suite's budget is spent; ``open`` before), training wall time
  summed over sittings, env steps per second over the whole run and over its last sitting (sittings may have
  shared the machine differently);
* ``<out>_curves.csv``: every evaluation of every run (steps, wall hours, test win rate, test return);
* ``<out>_wall.png``: test win rate against wall time (hours), one curve per run, so profiles are compared
  at equal CPU time rather than at equal env steps.

The profile of a run is read from its saved ``config.yml`` (its ``profile`` key, overridden by a
``-params profile:...`` of its ``args.yml``), and the env options of its ``--env-kwargs`` are appended.
"""

from __future__ import annotations

import argparse
import csv
import glob
import os
import re

import numpy as np
import yaml

from sb3_graphmarl.zoo.benchmark import (
    CALIBRATION_TARGETS, SUITES, combat_map, first_step_at, newest_runs, open_train_log,
)

_TABLE_ROW = re.compile(r"\|\s+(time_elapsed|total_timesteps)\s+\|\s+([0-9.]+)")


def wall_clock(train_log: str) -> tuple[np.ndarray, np.ndarray, float]:
    """``(env steps, training seconds)`` of a training log's logger tables, over all its sittings, and the
    env steps per second of the last sitting.

    Each sitting appends to the log with its own clock (``time_elapsed`` restarts at 0) and resumes from a
    checkpoint that may lie before the previous sitting's last table; so at every restart the entries from
    the new sitting's first table on are dropped and the new clock is offset by the training time the run
    had reached when the new sitting started (the earlier sittings' time at that first table's step, less the
    new sitting's own time to it). The pause between sittings is not counted.
    """
    sittings, elapsed = [], None
    with open_train_log(train_log) as handle:
        for line in handle:
            match = _TABLE_ROW.search(line)
            if match is None:
                continue
            key, value = match.groups()
            if key == "time_elapsed":
                elapsed = float(value)
            elif elapsed is not None:
                if not sittings or elapsed < sittings[-1][-1][1]:
                    sittings.append([])
                sittings[-1].append((float(value), elapsed))
                elapsed = None
    steps, seconds, last_rate = np.zeros(0), np.zeros(0), float("nan")
    for sitting in sittings:
        sitting_steps, sitting_seconds = np.asarray(sitting).T
        # The earlier sittings' time at this sitting's first table, less what this sitting took to get there.
        offset = float(np.interp(sitting_steps[0], steps, seconds)) - sitting_seconds[0] if steps.size else 0.0
        kept = steps < sitting_steps[0]
        steps, seconds = steps[kept], seconds[kept]
        steps = np.concatenate([steps, sitting_steps])
        seconds = np.concatenate([seconds, sitting_seconds + offset])
        if sitting_seconds[-1] > sitting_seconds[0]:
            last_rate = (sitting_steps[-1] - sitting_steps[0]) / (sitting_seconds[-1] - sitting_seconds[0])
    return steps, seconds, last_rate


def run_profile(run_folder: str) -> str:
    """The run's reference profile, followed by the env options it was given (``--env-kwargs``), if any:
    e.g. ``pymarl2 spawn_shuffle=False``."""
    config_dir = glob.glob(os.path.join(run_folder, "*", "config.yml"))
    if not config_dir:
        return "?"
    config = dict(yaml.unsafe_load(open(config_dir[0])))
    args = dict(yaml.unsafe_load(open(os.path.join(os.path.dirname(config_dir[0]), "args.yml"))))
    custom = dict(args.get("hyperparams") or {})
    profile = str(custom.get("profile", config.get("profile", "?")))
    env_kwargs = dict(args.get("env_kwargs") or {})
    return " ".join([profile, *(f"{key}={value}" for key, value in sorted(env_kwargs.items()))])


def target_columns(map_name: str, timesteps: np.ndarray, rates: np.ndarray) -> dict[str, object]:
    """The map's calibration target, the first step at it and ``met`` / ``missed`` / ``open`` (blank: none)."""
    target = CALIBRATION_TARGETS.get(map_name)
    if target is None:
        return dict(target="", steps_to_target="", target_met="")
    if rates[-1] >= target:
        verdict = "met"
    else:
        verdict = "missed" if timesteps[-1] >= SUITES["smac_calibration"].n_timesteps else "open"
    return dict(target=target, steps_to_target=first_step_at(timesteps, rates, target), target_met=verdict)


def collect(log_folders: list[str]) -> list[dict]:
    rows = []
    for log_folder in log_folders:
        for (setting, seed_folder, algo, env), run_folder in sorted(newest_runs(log_folder).items()):
            if setting:
                continue  # another setting's runs: a folder of their own
            seed = int(seed_folder.split("_")[1])
            data = np.load(os.path.join(run_folder, "evaluations.npz"))
            timesteps, rates = data["timesteps"], data["successes"].mean(axis=1)
            log = os.path.join(os.path.dirname(run_folder), f"{env}.train.log")
            # a record (``benchmark --record``) keeps it gzipped
            log = next((name for name in (log, f"{log}.gz") if os.path.isfile(name)), None)
            steps, seconds, last_rate = wall_clock(log) if log else (np.zeros(0), np.zeros(0), np.nan)
            hours = np.interp(timesteps, steps, seconds) / 3600 if steps.size else np.full(len(timesteps), np.nan)
            returns = data["results"].mean(axis=1)
            map_name = combat_map(env)
            rows.append(dict(
                algo=algo, profile=run_profile(run_folder), map=map_name,
                seed=seed, steps=int(timesteps[-1]), final_win=round(float(rates[-1]), 3),
                best_win=round(float(rates.max()), 3), steps_to_50=first_step_at(timesteps, rates, 0.5),
                steps_to_80=first_step_at(timesteps, rates, 0.8),
                **target_columns(map_name, timesteps, rates), hours=round(float(hours[-1]), 2),
                env_steps_per_s=round(float(timesteps[-1] / (hours[-1] * 3600)), 1) if hours[-1] > 0 else "",
                last_sitting_steps_per_s=round(last_rate, 1) if np.isfinite(last_rate) else "",
                curve=(hours, rates),
                evaluations=list(zip(timesteps.tolist(), hours.round(3).tolist(), rates.tolist(), returns.round(2).tolist())),
            ))
    return rows


def write(rows: list[dict], out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = [key for key in rows[0] if key not in ("curve", "evaluations")]
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(f"{out}.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    with open(f"{out}_curves.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["algo", "profile", "map", "seed", "timesteps", "hours", "test_win_rate", "test_return"])
        for row in rows:
            for evaluation in row["evaluations"]:
                writer.writerow([row["algo"], row["profile"], row["map"], row["seed"], *evaluation])
    with open(f"{out}.md", "w") as handle:
        handle.write("| " + " | ".join(columns) + " |\n|" + "---|" * len(columns) + "\n")
        for row in rows:
            handle.write("| " + " | ".join(str(row[key]) for key in columns) + " |\n")
    figure, axis = plt.subplots(figsize=(7, 4))
    for row in rows:
        hours, rates = row["curve"]
        axis.plot(hours, rates, label=f"{row['algo']} {row['map']} {row['profile']} seed {row['seed']}")
    axis.set(xlabel="wall time (h, one core)", ylabel="test win rate (32 greedy battles)", ylim=(0, 1))
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(f"{out}_wall.png", dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log_folders", nargs="+")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    rows = collect(args.log_folders)
    if not rows:
        raise SystemExit(f"no runs with evaluations under {args.log_folders}")
    write(rows, args.out)
    print(open(f"{args.out}.md").read())


if __name__ == "__main__":
    main()
