"""The G2ACG paper's comparison as aggregate statistics: interquartile mean (IQM) of the final test win
rates and the probability of improvement between algorithms, with stratified-bootstrap 95% intervals.

``python benchmarks/vd_comparison_report.py LOG_FOLDER [LOG_FOLDER ...] --out benchmarks/results/g2acg_paper/report``
reads the runs under the folders (``[<setting>/]seed_<s>/<algo>/<env>_<k>/evaluations.npz``, the newest
``k`` of each; ``--algos`` and ``--maps`` keep some), finished or not: a run's score is the mean test win
rate of its last ``--last`` evaluations, at the steps it reached (``--at-steps S`` scores every run at its
evaluations up to ``S`` instead and leaves out the runs that have not reached it, so runs cut off at
different points are compared at one budget). It writes ``<out>.md`` with

* per algorithm (and setting, for an ablation grid: the folder's name; a run outside a setting folder is
  the zoo's entry): runs, the steps they reached, IQM over all (map, seed) runs and its interval, on the
  maps that every algorithm has runs on (the others are named, and left out of both statistics);
* per pair of algorithms: the probability of improvement ``P(X > Y)``, the Mann-Whitney statistic averaged
  over the maps (ties count one half), and its interval;

* per run (map, algorithm, seed): the steps it reached, its test win rate at 500k and 1M steps, its last
  test, the mean and least test from 1M steps on, the first steps at 50% and 80%, and whether it finished
  (a ``benchmark --record`` copy, with its ``benchmark_row.json``) or not (an interim copy: cut off, or
  still training); this table is of the whole runs, also with ``--at-steps``;

and ``<out>_curves.png``, the test win rate curves per map (the mean over seeds and each run).

The statistics are those of ``zoo plot`` (:mod:`sb3_graphmarl.zoo.plot`, rliable's definitions), on runs that
may differ in number from map to map. Intervals resample the seeds within each map (the stratified
bootstrap of Agarwal et al., 2021, *Deep RL at the edge of the statistical precipice*), ``--reps`` times,
seeded.
"""

from __future__ import annotations

import argparse
import itertools
import os
from collections import defaultdict
from typing import NamedTuple

import numpy as np

from sb3_graphmarl.zoo.benchmark import combat_map, first_step_at, newest_runs
from sb3_graphmarl.zoo.plot import (
    pooled_interquartile_mean, probability_of_improvement, shared_tasks, stratified_bootstrap_interval,
)


class Run(NamedTuple):
    """One run's test curve: its label (algorithm, and setting for an ablation grid), map, evaluation steps
    and test win rates, its seed and whether it finished (its folder holds the run's ``benchmark_row.json``)."""

    label: str
    map: str
    steps: np.ndarray
    rates: np.ndarray
    seed: int
    finished: bool


def load_runs(
    folders: list[str],
    algos: list[str] | None = None,
    maps: list[str] | None = None,
    at_steps: int | None = None,
) -> list[Run]:
    """The newest run of each cell under ``folders`` (of ``algos`` on ``maps`` if given); ``at_steps``: each
    run's evaluations up to that step, and none of the runs that have not reached it."""
    runs = []
    for folder in folders:
        for (setting, seed_folder, algo, env), run in sorted(newest_runs(folder).items()):
            name = combat_map(env)
            if (algos and algo not in algos) or (maps and name not in maps):
                continue
            evaluations = np.load(os.path.join(run, "evaluations.npz"))
            steps, rates = evaluations["timesteps"], evaluations["successes"].mean(axis=1)
            if at_steps is not None:
                if steps.size == 0 or steps[-1] < at_steps:
                    continue
                rates, steps = rates[steps <= at_steps], steps[steps <= at_steps]
            if rates.size:
                label = algo + (f" ({setting})" if setting else "")
                finished = os.path.isfile(os.path.join(run, "benchmark_row.json"))
                runs.append(Run(label, name, steps, rates, int(seed_folder.split("_")[1]), finished))
    return runs


def on_shared_maps(runs: list[Run]) -> tuple[list[Run], list[str]]:
    """The runs on the maps that every label has runs on, and the maps left out: an IQM pools a label's runs
    over its maps, so labels scored on different maps would not be comparable."""
    maps_of: dict[str, set[str]] = defaultdict(set)
    for run in runs:
        maps_of[run.label].add(run.map)
    shared, left_out = shared_tasks(maps_of)
    return [run for run in runs if run.map in shared], left_out


def collect(
    runs: list[Run], last: int
) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, list[int]]]:
    """``{label: {map: scores of its runs}}`` (a run's score: the mean of its last ``last`` test win rates)
    and ``{label: steps each run reached}``, of the runs of :func:`load_runs`."""
    scores: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    reached: dict[str, list[int]] = defaultdict(list)
    for run in runs:
        scores[run.label][run.map].append(float(run.rates[-last:].mean()))
        reached[run.label].append(int(run.steps[-1]))
    return {label: {env: np.asarray(v) for env, v in maps_.items()} for label, maps_ in scores.items()}, dict(reached)


def plot_curves(runs: list[Run], out: str) -> None:
    """``<out>_curves.png``: test win rate against env steps, one panel per map, per label the mean over its
    runs (at the steps all of them reached) and each run thin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted({run.map for run in runs})
    figure, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 3.6), squeeze=False)
    colours = {label: f"C{k}" for k, label in enumerate(sorted({run.label for run in runs}))}
    for axis, name in zip(axes[0], names):
        for label, colour in colours.items():
            mine = [run for run in runs if run.map == name and run.label == label]
            if not mine:
                continue
            for run in mine:
                axis.plot(run.steps / 1e6, run.rates, color=colour, alpha=0.3, linewidth=0.8)
            common = min(len(run.steps) for run in mine)
            mean = np.mean([run.rates[:common] for run in mine], axis=0)
            axis.plot(mine[0].steps[:common] / 1e6, mean, color=colour, label=f"{label} ({len(mine)})")
        axis.set(title=name, xlabel="env steps (M)", ylabel="test win rate", ylim=(-0.02, 1.02))
        axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(f"{out}_curves.png", dpi=110)


def _percent(rate: float) -> str:
    return f"{100 * rate:.0f}%" if rate == round(rate, 2) else f"{100 * rate:.1f}%"


def _steps(n: int) -> str:
    """``1.2M``, ``440k`` or ``1,234``."""
    if n >= 1_000_000 and n % 100_000 == 0:
        return f"{n / 1e6:g}M"
    return f"{n // 1000}k" if n >= 1000 and n % 1000 == 0 else f"{n:,}"


def runs_table(runs: list[Run], at: tuple[int, int] = (500_000, 1_000_000)) -> str:
    """Markdown, one row per run (see the module docstring): ``at`` are the two steps of the "at" columns, the
    second also where the "from" column starts."""
    early, late = at
    lines = [
        f"| map | algorithm | seed | steps reached | at {_steps(early)} | at {_steps(late)} | last test "
        f"| mean (least) from {_steps(late)} | first at 50% | first at 80% | state |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in sorted(runs, key=lambda run: (run.map, run.label, run.seed)):
        def at_step(step: int) -> str:
            before = run.steps <= step
            return _percent(run.rates[before][-1]) if run.steps[-1] >= step and before.any() else ""

        later = run.rates[run.steps >= late]
        from_late = f"{_percent(later.mean())} ({_percent(later.min())})" if later.size else ""
        first = [first_step_at(run.steps, run.rates, level) for level in (0.5, 0.8)]
        reached = f"{int(run.steps[-1]):,}"
        state = "finished" if run.finished else "not finished"
        lines.append(
            f"| {run.map} | {run.label} | {run.seed} | {reached} | {at_step(early)} | {at_step(late)} | "
            f"{_percent(run.rates[-1])} | {from_late} | "
            + " | ".join("" if step == "" else _steps(step) for step in first)
            + f" | {state} |"
        )
    return "\n".join(lines) + "\n"


def report(
    scores: dict[str, dict[str, np.ndarray]], reached: dict[str, list[int]], reps: int, seed: int
) -> str:
    lines = [
        "| algorithm | runs (maps) | steps reached | IQM of the final test win rate | 95% interval |",
        "|---|---|---|---|---|",
    ]
    for algo in sorted(scores):
        maps = scores[algo]
        iqm = pooled_interquartile_mean(maps)
        low, high = stratified_bootstrap_interval(pooled_interquartile_mean, [maps], reps, seed)
        runs = sum(len(v) for v in maps.values())
        steps = sorted(reached[algo])
        span = f"{steps[0]:,}" if steps[0] == steps[-1] else f"{steps[0]:,}–{steps[-1]:,}"
        lines.append(
            f"| {algo} | {runs} ({', '.join(sorted(maps))}) | {span} | {iqm:.3f} | [{low:.3f}, {high:.3f}] |"
        )
    lines += ["", "| X | Y | P(X > Y) | 95% interval |", "|---|---|---|---|"]
    for x, y in itertools.permutations(sorted(scores), 2):
        if x > y:
            continue
        value = probability_of_improvement(scores[x], scores[y])
        low, high = stratified_bootstrap_interval(probability_of_improvement, [scores[x], scores[y]], reps, seed)
        lines.append(f"| {x} | {y} | {value:.3f} | [{low:.3f}, {high:.3f}] |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log_folders", nargs="+")
    parser.add_argument("--out", required=True)
    parser.add_argument("--last", type=int, default=5, help="evaluations averaged into a run's score")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--algos", nargs="+", help="keep these algorithms (all by default)")
    parser.add_argument("--maps", nargs="+", help="keep these maps, e.g. 8m_vs_9m (all by default)")
    parser.add_argument("--at-steps", type=int, help="score every run at this step (runs short of it left out)")
    args = parser.parse_args()
    if args.last < 1:
        parser.error(f"--last must be at least 1, got {args.last}")
    runs = load_runs(args.log_folders, args.algos, args.maps, args.at_steps)
    if not runs:
        raise SystemExit(f"no runs with evaluations under {args.log_folders} (after --algos/--maps/--at-steps)")
    plot_curves(runs, args.out)
    scored, left_out = on_shared_maps(runs)
    if not scored:
        raise SystemExit("no map has runs of every algorithm (see --algos/--maps)")
    note = f"Scored on the maps every algorithm has; left out: {', '.join(left_out)}.\n\n" if left_out else ""
    scores, reached = collect(scored, args.last)
    whole_runs = load_runs(args.log_folders, args.algos, args.maps)
    text = note + report(scores, reached, args.reps, args.seed) + "\n" + runs_table(whole_runs)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(f"{args.out}.md", "w") as handle:
        handle.write(text)
    print(text)


if __name__ == "__main__":
    main()
