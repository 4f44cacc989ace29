"""Learning curves and aggregate metrics from RL Zoo run folders.

A run is a folder ``<logs>/<algo>/<env>_<id>/``. Its curve is read from ``evaluations.npz`` (greedy test
episodes: win/success rate from ``successes``, team return from ``results``); a run without
evaluations (one killed before its first, or trained with ``--eval-freq -1``) falls back to its training
episodes in ``*monitor.csv`` (``battle_won``/``is_success`` columns, or the return ``r``), averaged over
bins of env steps. The two are different measures (greedy test episodes against exploring training
ones), so they are never pooled: each (algorithm, env, source) is a curve of its own, training-episode
curves are drawn dashed and labelled so, and the aggregates score the test evaluations only (the
training episodes only where no run has test evaluations).

:func:`plot_learning_curves` draws one panel per env with one line per algorithm and source: the mean
over runs (seeds) and a 95% confidence band (Student t over runs), the form of the G2ACG paper's Figure 2;
a rate's axis is always 0..1. :func:`aggregate_metrics` scores each run by its final value and reports,
per algorithm over all envs and seeds, the interquartile mean with a 95% stratified-bootstrap interval and
the probability of improvement over every other algorithm (both from rliable's ``metrics`` module).
"""

from __future__ import annotations

import argparse
import csv
import glob
import os
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

METRICS = ("win", "return", "length")
_METRIC_LABELS = {"win": "win / success rate", "return": "team return", "length": "episode length"}
#: What each source of a curve (:attr:`Run.source`) measures, as labels and messages name it.
SOURCES = {"evaluations": "test episodes", "monitor": "training episodes"}


@dataclass
class Run:
    """One training run's curve.

    :param algo: algorithm folder name
    :param env: env folder name (RL Zoo's ``EnvironmentName``, ``/`` written as ``-``)
    :param path: the run folder
    :param timesteps: ``(K,)`` env steps of each point
    :param values: metric name -> ``(K,)`` values (mean over the episodes of each point)
    :param source: ``"evaluations"`` or ``"monitor"``
    """

    algo: str
    env: str
    path: str
    timesteps: np.ndarray
    values: dict[str, np.ndarray]
    source: str


def _split_run_folder(path: str) -> tuple[str, str]:
    run_folder = os.path.basename(os.path.normpath(path))
    algo = os.path.basename(os.path.dirname(os.path.normpath(path)))
    env, _, run_id = run_folder.rpartition("_")
    if not env or not run_id.isdigit():
        raise ValueError(f"{path!r} is not an RL Zoo run folder (<logs>/<algo>/<env>_<run id>)")
    return algo, env


def _from_evaluations(path: str) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    file = os.path.join(path, "evaluations.npz")
    if not os.path.isfile(file):
        return None
    data = np.load(file)
    if len(data["timesteps"]) == 0:
        return None
    values = {"return": data["results"].mean(axis=1), "length": data["ep_lengths"].mean(axis=1)}
    if "successes" in data and data["successes"].size:
        values["win"] = data["successes"].mean(axis=1)
    return data["timesteps"].astype(np.int64), values


def _from_monitor(path: str, n_bins: int) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    rows: list[dict[str, str]] = []
    for file in sorted(glob.glob(os.path.join(path, "*monitor.csv"))):
        with open(file) as handle:
            handle.readline()  # the JSON header line of SB3's monitor files
            rows.extend(csv.DictReader(handle))
    if not rows:
        return None
    steps = np.cumsum([float(row["l"]) for row in rows])
    columns = {"return": [float(row["r"]) for row in rows], "length": [float(row["l"]) for row in rows]}
    win_key = next((key for key in ("battle_won", "is_success") if rows[0].get(key) not in (None, "")), None)
    if win_key is not None:
        columns["win"] = [float(row[win_key] in ("True", "1", "1.0")) for row in rows]
    edges = np.linspace(0.0, steps[-1], min(n_bins, len(rows)) + 1)
    bins = np.clip(np.searchsorted(edges, steps, side="left") - 1, 0, len(edges) - 2)
    filled = np.unique(bins)
    values = {key: np.array([np.mean(np.asarray(col)[bins == b]) for b in filled]) for key, col in columns.items()}
    return edges[filled + 1].astype(np.int64), values


def load_run(path: str, n_bins: int = 20) -> Run | None:
    """Read one run folder; None when it holds neither evaluations nor monitor episodes.

    :param path: ``<logs>/<algo>/<env>_<id>``
    :param n_bins: bins of env steps for monitor-only runs
    """
    algo, env = _split_run_folder(path)
    for source, loaded in (("evaluations", _from_evaluations(path)), ("monitor", _from_monitor(path, n_bins))):
        if loaded is not None:
            timesteps, values = loaded
            return Run(algo, env, path, timesteps, values, source)
    return None


def find_run_folders(
    log_folders: Sequence[str], algos: Sequence[str] | None = None, envs: Sequence[str] | None = None
) -> list[str]:
    """Run folders under RL Zoo log folders (``<folder>/<algo>/<env>_<id>``), or run folders given directly.

    :param algos: keep these algorithms only
    :param envs: keep these envs only (gym ids or folder names)
    """
    env_names = None if envs is None else {env.replace("/", "-") for env in envs}
    found = []
    for folder in log_folders:
        if not os.path.isdir(folder):
            raise ValueError(f"Log folder {folder!r} does not exist")
        candidates = [folder] if _is_run_folder(folder) else sorted(glob.glob(os.path.join(folder, "*", "*_[0-9]*")))
        for path in candidates:
            if not os.path.isdir(path) or not _is_run_folder(path):
                continue
            algo, env = _split_run_folder(path)
            if (algos is None or algo in algos) and (env_names is None or env in env_names):
                found.append(path)
    return found


def _is_run_folder(path: str) -> bool:
    return bool(glob.glob(os.path.join(path, "evaluations.npz")) or glob.glob(os.path.join(path, "*monitor.csv")))


def load_runs(
    log_folders: Sequence[str], algos: Sequence[str] | None = None, envs: Sequence[str] | None = None
) -> list[Run]:
    """All readable runs under ``log_folders`` (see :func:`find_run_folders`)."""
    runs = (load_run(path) for path in find_run_folders(log_folders, algos, envs))
    return [run for run in runs if run is not None]


def available_metric(runs: Sequence[Run], metric: str) -> str:
    """``metric`` if every run has it; ``"win"`` falls back to ``"return"`` for envs without a win flag."""
    if metric not in METRICS:
        raise ValueError(f"Unknown metric {metric!r}; choose one of {METRICS}")
    if all(metric in run.values for run in runs):
        return metric
    if metric == "win":
        return "return"
    raise ValueError(f"Not every run records {metric!r}")


def mean_and_ci(curves: np.ndarray, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Mean over runs and the half-width of a Student-t confidence interval, for ``(runs, K)`` curves."""
    from scipy import stats

    mean = curves.mean(axis=0)
    n_runs = curves.shape[0]
    if n_runs < 2:
        return mean, np.zeros_like(mean)
    sem = curves.std(axis=0, ddof=1) / np.sqrt(n_runs)
    return mean, sem * stats.t.ppf(0.5 + confidence / 2, df=n_runs - 1)


def curve_table(runs: Sequence[Run], metric: str) -> list[dict[str, float | str | int]]:
    """Rows ``algo, env, timestep, mean, ci95, n_runs, source``: the runs of one algorithm, env and source
    (:data:`SOURCES`) put on a common grid.

    Runs are interpolated onto the steps of the run with the most points, up to the shortest run's end;
    a warning names the runs that end early (an interrupted run left in a log folder, say).
    """
    rows: list[dict[str, float | str | int]] = []
    for (algo, env, source), group in _groups(runs).items():
        reference = max(group, key=lambda run: len(run.timesteps)).timesteps
        ends = [run.timesteps[-1] for run in group]
        end, longest = min(ends), max(ends)
        short = [run.path for run in group if run.timesteps[-1] < longest]
        if short:
            warnings.warn(
                f"{algo} on {env} ({SOURCES[source]}): the curve stops at {end} steps, where the shortest of its "
                f"{len(group)} runs ends ({longest} for the longest); runs ending early: {short}",
                stacklevel=2,
            )
        grid = reference[reference <= end]
        if grid.size == 0:
            grid = reference[:1]
        curves = np.stack([np.interp(grid, run.timesteps, run.values[metric]) for run in group])
        mean, ci = mean_and_ci(curves)
        rows.extend(
            dict(algo=algo, env=env, timestep=int(t), mean=float(m), ci95=float(c), n_runs=len(group), source=source)
            for t, m, c in zip(grid, mean, ci)
        )
    return rows


def _groups(runs: Sequence[Run]) -> dict[tuple[str, str, str], list[Run]]:
    """The runs of each ``(algo, env, source)``, sorted."""
    groups: dict[tuple[str, str, str], list[Run]] = {}
    for run in runs:
        groups.setdefault((run.algo, run.env, run.source), []).append(run)
    return dict(sorted(groups.items()))


def curve_figure(rows: Sequence[dict], metric: str) -> Figure:
    """The figure of :func:`curve_table`'s rows: one panel per env, one line per algorithm and source (the
    mean, with its 95% band), training-episode curves dashed; a rate's axis spans 0..1.

    :param rows: rows of :func:`curve_table`
    :param metric: the metric of the rows
    """
    from matplotlib.figure import Figure

    envs = sorted({row["env"] for row in rows})
    algos = sorted({row["algo"] for row in rows})
    colors = {algo: f"C{i}" for i, algo in enumerate(algos)}
    figure = Figure(figsize=(4.5 * len(envs), 3.6))
    axes = figure.subplots(1, len(envs), squeeze=False)[0]
    for axis, env in zip(axes, envs):
        curves: dict[tuple[str, str], list[dict]] = {}
        for row in rows:
            if row["env"] == env:
                curves.setdefault((row["algo"], row["source"]), []).append(row)
        for (algo, source), points in sorted(curves.items()):
            steps = np.array([row["timestep"] for row in points], dtype=float)
            mean = np.array([row["mean"] for row in points])
            ci = np.array([row["ci95"] for row in points])
            label = algo if source == "evaluations" else f"{algo}, {SOURCES[source]}"
            axis.plot(
                steps, mean, color=colors[algo], linestyle="-" if source == "evaluations" else "--",
                label=f"{label} ({points[0]['n_runs']})", marker="o" if len(steps) == 1 else None,
                clip_on=metric != "win",  # a rate of 0 or 1 lies on the axis' edge: drawn whole
            )
            low, high = mean - ci, mean + ci
            if metric == "win":
                low, high = np.clip(low, 0.0, 1.0), np.clip(high, 0.0, 1.0)
            axis.fill_between(steps, low, high, color=colors[algo], alpha=0.2)
        if metric == "win":
            axis.set_ylim(0.0, 1.0)
        sources = {source for _, source in curves}
        prefix = ""  # a panel of one source says which; the legend tells the curves of a mixed one apart
        if len(sources) == 1:
            prefix = "test " if "evaluations" in sources else "training-episode "
        axis.set_title(env)
        axis.set_xlabel("env steps")
        axis.set_ylabel(prefix + _METRIC_LABELS[metric])
        axis.grid(alpha=0.3)
        axis.legend(fontsize="small", title="algo (runs)")
    figure.tight_layout()
    return figure


def plot_learning_curves(runs: Sequence[Run], output: str, metric: str = "win", table: str | None = None) -> str:
    """Draw mean and 95% CI curves (:func:`curve_figure`) into ``output`` (PNG).

    :param table: also write the curves' rows (:func:`curve_table`, computed once for both) to this CSV file
    :return: the metric actually drawn (see :func:`available_metric`)
    """
    if not runs:
        raise ValueError("No runs to plot: no evaluations.npz or monitor.csv found")
    metric = available_metric(runs, metric)
    rows = curve_table(runs, metric)
    os.makedirs(os.path.dirname(os.path.abspath(output)), exist_ok=True)
    curve_figure(rows, metric).savefig(output, dpi=120)
    if table is not None:
        write_csv(rows, table)
    return metric


def scored_runs(runs: Sequence[Run]) -> list[Run]:
    """The runs :func:`aggregate_metrics` scores: those with test evaluations; the training-episode ones
    only where no run has test evaluations (the two measures are never pooled)."""
    source = "evaluations" if any(run.source == "evaluations" for run in runs) else "monitor"
    return [run for run in runs if run.source == source]


def shared_tasks(tasks: Mapping[str, Iterable[str]]) -> tuple[list[str], list[str]]:
    """The tasks every algorithm has runs on, and the others, both sorted: statistics that pool an
    algorithm's runs over its tasks compare algorithms only on tasks all of them have.

    :param tasks: ``{algorithm: the tasks it has runs on}``
    """
    sets = [set(names) for names in tasks.values()]
    shared = set.intersection(*sets) if sets else set()
    return sorted(shared), sorted(set().union(*sets) - shared)


def final_scores(runs: Sequence[Run], metric: str) -> dict[str, dict[str, np.ndarray]]:
    """Per algorithm and env the final values of every run, ``{algo: {env: (n_runs,)}}``, on the envs every
    algorithm has (an env that some algorithm lacks cannot enter a comparison and is left out with a
    warning). The run counts may differ between algorithms and envs: the aggregates take groups of any size.

    :param runs: runs of one source (see :func:`scored_runs`)
    """
    if len({run.source for run in runs}) > 1:
        raise ValueError("final scores of test evaluations and of training episodes cannot be pooled")
    groups = {(algo, env): group for (algo, env, _), group in _groups(runs).items()}
    algos = sorted({algo for algo, _ in groups})
    envs, others = shared_tasks({algo: [env for a, env in groups if a == algo] for algo in algos})
    if not envs:
        raise ValueError("No env has runs of every algorithm: nothing to aggregate")
    if others:
        left_out = {env: sorted(algo for algo in algos if (algo, env) in groups) for env in others}
        warnings.warn(f"aggregates leave out the envs not every algorithm has (env: algorithms with runs): {left_out}")
    return {
        algo: {env: np.array([run.values[metric][-1] for run in groups[algo, env]]) for env in envs}
        for algo in algos
    }


def interquartile_mean(scores: np.ndarray) -> float:
    """rliable's interquartile mean: the 25% trimmed mean of all ``scores`` (any shape, pooled)."""
    from rliable import metrics

    return float(metrics.aggregate_iqm(np.asarray(scores, dtype=float).reshape(-1, 1)))


def probability_of_improvement(x: Mapping[str, np.ndarray], y: Mapping[str, np.ndarray]) -> float:
    """rliable's ``P(X > Y)`` (per task the fraction of run pairs in which X scores higher, ties counting one
    half), averaged over the tasks both have; a task may hold different numbers of runs of X and of Y and of
    other tasks (NaN when they share none).

    :param x: ``{task: scores of X's runs}``
    :param y: ``{task: scores of Y's runs}``
    """
    from rliable import metrics

    per_task = [
        metrics.probability_of_improvement(np.asarray(x[task], float)[:, None], np.asarray(y[task], float)[:, None])
        for task in sorted(set(x) & set(y))
    ]
    return float(np.mean(per_task)) if per_task else float("nan")


def stratified_bootstrap_interval(
    statistic: Callable[..., float], samples: Sequence[Mapping[str, np.ndarray]], reps: int, seed: int
) -> tuple[float, float]:
    """95% interval of ``statistic(*samples)`` under the stratified bootstrap (Agarwal et al., 2021): each
    sample's runs resampled with replacement within each task.

    :param samples: ``{task: scores of the runs}`` per argument of ``statistic``
    """
    rng = np.random.default_rng(seed)
    values = []
    for _ in range(reps):
        drawn = [
            {task: runs[rng.integers(0, len(runs), len(runs))] for task, runs in sample.items()} for sample in samples
        ]
        values.append(statistic(*drawn))
    low, high = np.nanpercentile(values, [2.5, 97.5])
    return float(low), float(high)


def pooled_interquartile_mean(sample: Mapping[str, np.ndarray]) -> float:
    """:func:`interquartile_mean` of the runs of every task of ``{task: scores of the runs}`` together."""
    return interquartile_mean(np.concatenate(list(sample.values())))


def aggregate_metrics(
    runs: Sequence[Run], metric: str = "win", reps: int = 2000, seed: int = 0
) -> tuple[list[dict], list[dict]]:
    """IQM with a 95% stratified-bootstrap interval per algorithm, and pairwise probabilities of improvement,
    over the final values of every run on the envs all algorithms have (see :func:`final_scores`); an IQM
    row's ``n_runs`` counts its runs on all those envs together.

    :param reps: bootstrap resamples
    :param seed: seed of the bootstrap
    :return: ``(iqm_rows, improvement_rows)``
    """
    runs = scored_runs(runs)
    metric = available_metric(runs, metric)
    scores = final_scores(runs, metric)
    source = runs[0].source
    iqm_rows = []
    for algo, by_env in scores.items():
        low, high = stratified_bootstrap_interval(pooled_interquartile_mean, [by_env], reps, seed)
        pooled = np.concatenate(list(by_env.values()))
        iqm_rows.append(
            dict(algo=algo, metric=metric, iqm=pooled_interquartile_mean(by_env), ci_low=low, ci_high=high,
                 mean=float(pooled.mean()), n_runs=len(pooled), n_envs=len(by_env), source=source)
        )
    improvement_rows = [
        dict(
            algo_x=x,
            algo_y=y,
            metric=metric,
            probability_of_improvement=probability_of_improvement(scores[x], scores[y]),
            source=source,
        )
        for x in scores
        for y in scores
        if x != y
    ]
    return iqm_rows, improvement_rows


def write_csv(rows: Sequence[dict], path: str) -> None:
    """Write dict rows as a CSV file (the columns of all rows; a row without one leaves it empty)."""
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(dict.fromkeys(key for row in rows for key in row)))
        writer.writeheader()
        writer.writerows(rows)


PLOT_DESCRIPTION = """\
Draw learning curves (mean and 95% CI over seeds, one panel per env) from RL Zoo log folders into a PNG,
with the curves, the IQM per algorithm and the probabilities of improvement as CSV files beside it.
Test evaluations (evaluations.npz) and the training episodes of runs without them (monitor.csv) are
separate curves, the latter dashed, and the aggregates score the test evaluations."""


def plot_command(argv: Sequence[str] | None = None) -> None:
    """``python -m sb3_graphmarl.zoo plot``: curves PNG, curve CSV and aggregate CSVs from RL Zoo logs."""
    parser = argparse.ArgumentParser(prog="python -m sb3_graphmarl.zoo plot", description=PLOT_DESCRIPTION)
    parser.add_argument("-f", "--log-folder", nargs="+", default=["logs"], help="RL Zoo log folders or run folders")
    parser.add_argument("-a", "--algos", nargs="+", default=None, help="algorithms to include (default: all)")
    parser.add_argument("-e", "--env", nargs="+", default=None, help="envs to include (default: all)")
    parser.add_argument("-o", "--output", default="learning_curves.png", help="PNG path; CSVs are written beside it")
    parser.add_argument("-m", "--metric", default="win", choices=METRICS, help="win (falls back to return), return or length")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples of the aggregate intervals")
    args = parser.parse_args(argv)

    runs = load_runs(args.log_folder, args.algos, args.env)
    if not runs:
        raise SystemExit(f"No runs (evaluations.npz or monitor.csv) under {args.log_folder}")
    stem = os.path.splitext(args.output)[0]
    metric = plot_learning_curves(runs, args.output, args.metric, table=f"{stem}.csv")
    print(f"{len(runs)} runs, metric {metric}: {args.output}, {stem}.csv")
    try:
        iqm_rows, improvement_rows = aggregate_metrics(runs, metric, reps=args.reps)
    except ValueError as error:
        print(f"No aggregate metrics: {error}")
        return
    source = iqm_rows[0]["source"]
    left_out = [run.path for run in runs if run.source != source]
    print(f"aggregates of the {SOURCES[source]}" + (
        f" (left out: {len(left_out)} runs with training episodes only, {left_out})" if left_out else ""
    ))
    write_csv(iqm_rows, f"{stem}_iqm.csv")
    for row in iqm_rows:
        interval = f"[{row['ci_low']:.3f}, {row['ci_high']:.3f}]"
        print(f"  {row['algo']}: IQM {row['iqm']:.3f} {interval} over {row['n_runs']} runs on {row['n_envs']} envs")
    if improvement_rows:
        write_csv(improvement_rows, f"{stem}_improvement.csv")
        for row in improvement_rows:
            print(f"  P({row['algo_x']} > {row['algo_y']}) = {row['probability_of_improvement']:.2f}")
