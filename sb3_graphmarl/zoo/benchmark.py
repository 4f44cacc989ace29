"""``benchmark``: run a named suite (algorithms x envs x settings x seeds x budget) as an Optuna grid study
and tabulate the results.

Each cell of the grid is one ``python -m sb3_graphmarl.zoo train`` process, so a run is reproducible from
its row's command alone. The grid is an Optuna study on an RDB storage (``--storage``, any SQLAlchemy URL;
default ``sqlite:///<log folder>/benchmark.db``) whose :class:`~optuna.samplers.GridSampler` hands each
cell to one trial: every ``benchmark`` process started with the same grid and storage, on this machine or
another, is a worker of the same study, and ``--jobs K`` makes one process K workers. A cell is held by the
trial of lowest number that names it (:func:`refuse_duplicate`), so no cell runs twice; the sampler hands
the cells out in an order of its own (shuffled, the same in every study). A finished cell's table row
lives in its trial's user attributes, and in ``benchmark_row.json`` in its run folder; a grid whose cells
have all finished trains nothing.

Runs of seed ``s`` log to ``<log folder>/seed_<s>`` (``<log folder>/<setting>/seed_<s>`` for a suite with
named settings): parallel runs then never share an RL Zoo ``<algo>/<env>`` folder, whose run ids are not
safe against concurrent creation. The table (markdown and CSV) has one row per run with its final test
win rate and return, wall time, run folder and command; the learning curves are drawn as by ``plot``.

Sittings. A worker's trials send Optuna heartbeats (``--heartbeat-interval``); the trial of a worker killed
without a word is failed once its heartbeat is older than ``--grace-period`` and put back in the queue
(:class:`~optuna.storages.RetryHeartbeatStaleTrialCallback`), for the next worker to take. A cell whose
training failed, or whose worker was stopped (Ctrl-C, SIGTERM: the trainings are stopped with it), is queued again
when a worker of the grid starts. With ``--checkpoint-every K`` each run saves a checkpoint every K env
steps (``train --checkpoint-every``), and with ``--resume`` a cell cut off after a checkpoint goes on from
it (``train --resume``) instead of training again; its row sums the wall time of its sittings and lists
the steps it resumed at. ``--resume`` also takes a run that finished before the study (a
``benchmark_row.json`` with the same command in the cell's latest run folder) as the cell's result. None of
these flags is part of a row's command: they decide how a run is split into sittings, not what it
trains. ``--status`` reads the study and the run folders and trains nothing.

The study is named after the suite and its grid (``<suite>-<digest of the cells' commands>``), so
workers given the same suite, overrides and train flags meet in one study; ``--study-name`` names it
instead (a study made for another grid is refused).

``--record DIR`` keeps a copy of each finished run's light files (its row, ``evaluations.npz`` and the
RL Zoo config files: kilobytes, no models) in ``DIR``, laid out as in the log folder, so a long suite can be
committed as it goes. Copying ``DIR`` back into a lost log folder lets ``--resume`` take those runs as
finished.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import glob
import gzip
import hashlib
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from sb3_graphmarl.common.atomic import write_text_atomically
from sb3_graphmarl.zoo.catalog import ALGORITHMS
from sb3_graphmarl.zoo.sittings import canonical_arguments, latest_run_folder, run_checkpoints, run_identity

if TYPE_CHECKING:
    import optuna

    from sb3_graphmarl.zoo.plot import Run

PAPER_MAPS = ("2s3z", "3s5z", "8m", "8m_vs_9m")
VD_ALGOS = ("qmix", "dicg", "gacg", "g2acg")
#: The MPE-style tasks of the MAHGAC paper, and the algorithms of its benchmark.
MPE_TASKS = ("CooperativeNavigation", "LinearFormation", "PolygonFormation", "ConfrontingPursuit")
MPE_ALGOS = ("mahgac", "maac", "ppo_hgat", "ppo_mlp")
#: The MAHGAC paper's other baselines, run at their own reference profiles (``zoo/<algo>.yml``).
MPE_BASELINES = ("maddpg", "dgn", "g2anet")
#: A run's command after the Python executable, before the train flags.
TRAIN = ("-m", "sb3_graphmarl.zoo", "train")
NO_EVALUATION = dict(win_rate="", best_win_rate="", steps_to_50="", steps_to_80="", mean_return="", timesteps="")
#: File in a finished run's folder holding its table row.
ROW_FILE = "benchmark_row.json"
#: Files of a finished run kept by ``--record``: its test episodes, RL Zoo's config files and, copied last so
#: that a record holding a row is complete, its row.
RECORD_FILES = ("evaluations.npz", "*/config.yml", "*/args.yml", "*/command.txt", ROW_FILE)
#: The grid's parameter: the index of the cell a trial runs in the grid (its study's ``cells`` attribute).
CELL_PARAM = "cell"


@dataclass(frozen=True)
class Setting:
    """A named variant of a suite's runs (its own log folder and train flags).

    :param name: the variant's name (its runs log to ``<log folder>/<name>``; ``""``: the log folder itself)
    :param algo_args: the variant's ``train`` flags for each algorithm, as ``(algo, flags)`` pairs (the env
        options of one algorithm's layout, or PPO's ``batch_size``, which follows the team size)
    """

    name: str = ""
    algo_args: tuple[tuple[str, tuple[str, ...]], ...] = ()

    def args(self, algo: str) -> tuple[str, ...]:
        """The variant's flags for a run of ``algo``."""
        return dict(self.algo_args).get(algo, ())


@dataclass(frozen=True)
class Suite:
    """A benchmark grid.

    :param algos: zoo algorithm names
    :param envs: gymnasium ids
    :param seeds: one run per seed
    :param n_timesteps: env steps per run
    :param checkpoint_every: env steps between the checkpoints of a run (0: none), for runs longer than a
        sitting
    :param train_args: ``train`` arguments of every run of the suite (its test protocol), before ``--train-args``
    :param settings: the variants each (algorithm, env, seed) runs in (by default one, with no flags of its own)
    :param hyperparams: the hyperparameter file variant the runs read: ``zoo/<algo>_<hyperparams>.yml``
        (``""``: the zoo's own ``zoo/<algo>.yml``)
    :param name: the suite's name (its study's, see :func:`study_name`)
    """

    algos: tuple[str, ...]
    envs: tuple[str, ...]
    seeds: tuple[int, ...]
    n_timesteps: int
    checkpoint_every: int = 0
    train_args: tuple[str, ...] = ()
    settings: tuple[Setting, ...] = (Setting(),)
    hyperparams: str = ""
    name: str = field(default="", compare=False)

    def quick(self) -> Suite:
        """The same grid at one seed and 2000 steps, without checkpoints (a check that every cell runs)."""
        return replace(self, seeds=self.seeds[:1], n_timesteps=min(self.n_timesteps, 2000), checkpoint_every=0)


@dataclass(frozen=True)
class Cell:
    """One run of a grid.

    :param algo: zoo algorithm name
    :param env: gymnasium id
    :param seed: the run's seed
    :param setting: the name of its :class:`Setting`
    :param command: its ``train`` command (sitting flags included)
    :param log_folder: the folder whose ``seed_<s>`` its runs log to
    """

    algo: str
    env: str
    seed: int
    setting: str
    command: tuple[str, ...]
    log_folder: str

    @property
    def key(self) -> str:
        """The cell's identity in its study: its command as a row shows it."""
        return _display_command(self.command)


def _combat(*maps: str) -> tuple[str, ...]:
    return tuple(f"graphmarl/Combat-{name}-v0" for name in maps)


def _team_size(n_agents: int) -> Setting:
    """The MPE tasks at team size ``n_agents``, the entity graph padded to it. RL Zoo's ``--env-kwargs``
    replaces an entry's ``env_kwargs``, so MLP-PPO's flat observation is asked for again; PPO's batch is a
    quarter of its rollout (50 steps of ``N`` agents in each of 12 worlds), as in the ``mpe_cpu`` entries."""
    env = ("--env-kwargs", f"N:{n_agents}", f"n_max:{n_agents}")
    batch = ("-params", f"batch_size:{50 * 12 * n_agents // 4}")
    return Setting(f"N{n_agents}", (
        ("mahgac", env), ("maac", env), ("ppo_hgat", (*env, *batch)), ("ppo_mlp", (*env, "graph_obs:False", *batch)),
        *((algo, env) for algo in MPE_BASELINES),
    ))


#: One factor each, changed from the ``mpe_cpu`` profile (whose recorded MAAC runs settle where every agent
#: drives to the centre of the formation): the ``soft_ac_plateau`` suite's variants, as ``-params`` values.
#: The actor also reads the agent's entity graph (its teammates' and the landmarks' offsets), no agent ids.
TEAMMATES = (
    "policy_kwargs:dict(agent_id=False, features_extractor_kwargs=dict(keys=("
    "'obs', 'entities', 'entity_mask', 'entity_group')))"
)
PLATEAU_FACTORS: dict[str, tuple[str, ...]] = {
    "cpu": (),
    "ids": ("policy_kwargs:dict(agent_id=True)",),
    "teammates": (TEAMMATES,),
    "centred": ("reward_centering:True",),
    "no_decay": ("policy_kwargs:dict(agent_id=False, critic_weight_decay=0.0)",),
    "auto_alpha": ("ent_coef:'auto'",),
    "alpha_0.1": ("ent_coef:0.1",),
    "expected_pg": ("policy_gradient:'expected'",),
    # Not single factors: pairs of the factors above, and MAAC's own script.
    "teammates_ids": (
        "policy_kwargs:dict(agent_id=True, features_extractor_kwargs=dict(keys=("
        "'obs', 'entities', 'entity_mask', 'entity_group')))",
    ),
    "teammates_centred": (
        TEAMMATES,
        "reward_centering:True",
    ),
    # The combined variant with four updates per step of the 12 teams: the same team steps, four times the
    # gradient steps (on-policy PPO's 5 epochs over each rollout reuse its data too).
    "teammates_centred_4updates": (
        TEAMMATES,
        "reward_centering:True",
        "gradient_steps:4",
    ),
    "teammates_4updates": (
        TEAMMATES,
        "gradient_steps:4",
    ),
    # For MAHGAC, whose HGAT actor reads the entity graph already: teammates_centred_4updates's counterpart.
    "centred_4updates": (
        "reward_centering:True",
        "gradient_steps:4",
    ),
    "maac_script": (
        "batch_size:1024", "tau:0.001", "gamma:0.99", "train_freq:8", "gradient_steps:4", "learning_starts:1000",
        "policy_kwargs:dict(agent_id=True)",
    ),
}


#: Variants that train on other episodes than they are tested on: ``fixed_length`` trains on episodes that
#: run to the time limit, as MAAC's tasks do (the tests still end on success).
PLATEAU_TRAINING_EPISODES: dict[str, tuple[str, str]] = {
    "teammates_centred_4updates_fixed_length": ("teammates_centred_4updates", "terminate_on_success:False"),
}


def _plateau_factor(name: str, params: tuple[str, ...], training_env: tuple[str, ...] = ()) -> Setting:
    """MAAC's runs of a plateau variant, and MAHGAC's where the variant leaves the policy's networks and inputs
    alone (its ``policy_kwargs`` are MAAC's: agent ids, the actor's observation keys)."""
    team = ("N:3", "n_max:3")
    env = ("--env-kwargs", *team, *training_env, *(("--eval-env-kwargs", *team) if training_env else ()))
    flags = (*env, *(("-params", *params) if params else ()))
    algos = ("maac",) if any(param.startswith("policy_kwargs:") for param in params) else ("maac", "mahgac")
    return Setting(name, tuple((algo, flags) for algo in algos))


def _plateau_settings() -> tuple[Setting, ...]:
    factors = [_plateau_factor(name, params) for name, params in PLATEAU_FACTORS.items()]
    return (*factors, *(
        _plateau_factor(name, PLATEAU_FACTORS[factor], (env_kwarg,))
        for name, (factor, env_kwarg) in PLATEAU_TRAINING_EPISODES.items()
    ))


#: The G2ACG paper's ablations (heads at message coefficient 0.5; propagation layers), each a variant of the
#: zoo's g2acg entry (8 heads, coefficient 0.5, 2 layers): its coordination options with one of them changed.
#: The entry itself is the ablation's unnamed setting, so its runs are ``g2acg_paper``'s G2ACG runs on the
#: map (same command, same folder), taken from them when both suites run on one log folder.
G2ACG_COORDINATION = (
    "mode='official', n_groups=2, window=10, embed_dim=10, edge_threshold=0.5, group_loss_weight=0.01, "
    "message_coef=0.5"
)
G2ACG_ABLATION = {"heads1": (1, 2), **{f"layers{n}": (8, n) for n in (1, 3, 4)}}


def _g2acg_variant(name: str, heads: int, n_layers: int) -> Setting:
    options = f"{G2ACG_COORDINATION}, heads={heads}, n_layers={n_layers}"
    return Setting(name, (("g2acg", ("-params", f"policy_kwargs:dict(coordination_kwargs=dict({options}))")),))


#: The protocol of the combat suites: 32 greedy battles every 20k steps, the starting formation pinned
#: (fixed, as in SMAC) so that a change of the env's default cannot change what a resumed run trains.
COMBAT_TEST = ("--eval-freq", "20000", "--env-kwargs", "spawn_shuffle:False")

#: The ``smac_calibration`` targets: the least final test win rate by the suite's 2M steps, per map (SMAC's QMIX
#: curves approach 100% on 8m and 2s3z within 2M steps; pymarl's QMIX wins 3s5z at 2M). 8m_vs_9m has none.
CALIBRATION_TARGETS: dict[str, float] = {"8m": 0.9, "2s3z": 0.9, "3s5z": 0.8}

#: The test protocol of the MPE suites: 100 greedy episodes over 10 worlds every 20k team steps.
MPE_TEST = ("--eval-freq", "20000", "--eval-episodes", "100", "--n-eval-envs", "10")

#: Named suites. ``vd_curves`` is the learning-curve grid of the value-decomposition benchmark (two of the paper's maps, 1M steps);
#: ``smac_calibration`` QMIX on the paper's maps at SMAC's 2M-step budget, tested on 32 greedy battles
#: every 20k steps, to compare with QMIX's published win rates on StarCraft II; ``g2acg_paper`` the G2ACG
#: paper's four methods on its four maps at that protocol and the calibrated profile (the zoo's combat
#: entries: pymarl2), 3 seeds (the paper's 5: ``--seeds 0 1 2 3 4``; its first two maps first: ``--envs``),
#: and ``g2acg_ablation`` its heads and layers ablations on 8m_vs_9m (report:
#: ``benchmarks/vd_comparison_report.py``). ``mpe_tasks`` and
#: ``mpe_scale`` are the MAHGAC paper's two tables (the four tasks at N = 3; cooperative navigation at
#: N = 3, 5, 10, 15) at a CPU budget of 100k team steps, with the ``mpe_cpu`` hyperparameters;
#: ``mpe_baselines`` adds MADDPG, DGN and G2ANet to the first table at the same budget and protocol, each at
#: its reference profile; ``soft_ac_plateau`` MAAC on the two formation tasks at N = 3 at that budget, one
#: factor of :data:`PLATEAU_FACTORS` changed per variant (MAHGAC too with ``--algos mahgac``, on the variants
#: that leave the policy's networks alone).
SUITES: dict[str, Suite] = {
    "smoke": Suite(("qmix", "g2acg"), _combat("3m"), (0,), 2_000),
    "small": Suite(VD_ALGOS, _combat("3m", "8m"), (0, 1, 2), 100_000),
    "vd_curves": Suite(VD_ALGOS, _combat("3s5z", "8m_vs_9m"), (0, 1, 2), 1_000_000, checkpoint_every=100_000),
    "smac_calibration": Suite(
        ("qmix",), _combat("2s3z", "8m", "3s5z", "8m_vs_9m"), (0, 1, 2), 2_000_000,
        checkpoint_every=100_000, train_args=COMBAT_TEST,
    ),
    "g2acg_paper": Suite(
        VD_ALGOS, _combat("8m_vs_9m", "3s5z", "8m", "2s3z"), (0, 1, 2), 2_000_000,
        checkpoint_every=100_000, train_args=COMBAT_TEST,
    ),
    "g2acg_ablation": Suite(
        ("g2acg",), _combat("8m_vs_9m"), (0, 1, 2), 2_000_000, checkpoint_every=100_000, train_args=COMBAT_TEST,
        settings=(Setting(), *(_g2acg_variant(name, *options) for name, options in G2ACG_ABLATION.items())),
    ),
    "mpe_tasks": Suite(
        MPE_ALGOS, tuple(f"graphmarl/{task}-v0" for task in MPE_TASKS), (0, 1, 2), 100_000,
        checkpoint_every=10_000, train_args=MPE_TEST, settings=(_team_size(3),), hyperparams="mpe_cpu",
    ),
    "soft_ac_plateau": Suite(
        ("maac",), ("graphmarl/PolygonFormation-v0", "graphmarl/LinearFormation-v0"), (0,), 100_000,
        checkpoint_every=10_000, train_args=MPE_TEST,
        settings=_plateau_settings(),
        hyperparams="mpe_cpu",
    ),
    "mpe_baselines": Suite(
        MPE_BASELINES, tuple(f"graphmarl/{task}-v0" for task in MPE_TASKS), (0, 1, 2), 100_000,
        checkpoint_every=10_000, train_args=MPE_TEST, settings=(_team_size(3),),
    ),
    "mpe_scale": Suite(
        MPE_ALGOS, ("graphmarl/CooperativeNavigation-v0",), (0, 1, 2), 100_000, checkpoint_every=10_000,
        train_args=MPE_TEST, settings=tuple(_team_size(n) for n in (3, 5, 10, 15)), hyperparams="mpe_cpu",
    ),
}
SUITES = {name: replace(suite, name=name) for name, suite in SUITES.items()}


def hyperparams_variant(algo: str, variant: str) -> str:
    """The ``--conf-file`` of ``algo``'s hyperparameter file variant ``zoo/<algo>_<variant>.yml``: the path
    relative to the working directory when run from a checkout (the rows show it so), else the packaged file.

    :raises ValueError: when no such file exists
    """
    name = f"{algo}_{variant}.yml"
    local = os.path.join("zoo", name)
    if os.path.isfile(local):
        return local
    from sb3_graphmarl.zoo.registration import hyperparams_file

    packaged = hyperparams_file(algo).with_name(name)
    if not packaged.is_file():
        raise ValueError(f"no hyperparameter file {name} for {algo} (looked for {local} and {packaged})")
    return str(packaged)


def grid_cells(
    suite: Suite, log_folder: str, extra_args: Sequence[str] = (), checkpoint_every: int | None = None
) -> list[Cell]:
    """The cells of ``suite`` in grid order (env, algorithm, setting, seed), each with its ``train`` command.

    :param extra_args: ``train`` flags of every run, after the suite's and the setting's
    :param checkpoint_every: env steps between checkpoints of each run (0: none; None: the suite's)
    """
    if checkpoint_every is None:
        checkpoint_every = suite.checkpoint_every
    if checkpoint_every < 0:
        raise ValueError(f"checkpoint_every must be >= 0, got {checkpoint_every}")
    sitting = ["--checkpoint-every", str(checkpoint_every)] if checkpoint_every else []
    for setting in suite.settings:
        missing = [algo for algo in suite.algos if setting.algo_args and algo not in dict(setting.algo_args)]
        if missing:
            raise ValueError(
                f"the setting {setting.name!r} of suite {suite.name!r} is defined for "
                f"{sorted(dict(setting.algo_args))}, not for {missing}: leave those out of --algos or the "
                f"setting out of --settings"
            )
    cells = []
    for env in suite.envs:
        for algo in suite.algos:
            conf = ["--conf-file", hyperparams_variant(algo, suite.hyperparams)] if suite.hyperparams else []
            for setting in suite.settings:
                folder = os.path.join(log_folder, setting.name) if setting.name else log_folder
                for seed in suite.seeds:
                    command = (
                        sys.executable, *TRAIN, "--algo", algo, "--env", env, "--seed", str(seed),
                        "-n", str(suite.n_timesteps), "-f", os.path.join(folder, f"seed_{seed}"), *conf,
                        *suite.train_args, *setting.args(algo), *extra_args, *sitting,
                    )
                    cells.append(Cell(algo, env, seed, setting.name, command, folder))
    return cells


def run_commands(
    suite: Suite, log_folder: str, extra_args: Sequence[str] = ()
) -> list[tuple[str, str, int, list[str]]]:
    """``(algo, env, seed, command)`` for each run of ``suite`` (without checkpoints)."""
    return [
        (cell.algo, cell.env, cell.seed, list(cell.command))
        for cell in grid_cells(suite, log_folder, extra_args, checkpoint_every=0)
    ]


#: ``prctl`` of the C library where there is one (Linux), for :func:`_end_with_parent`.
_PRCTL = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None
_PR_SET_PDEATHSIG = 1


def _end_with_parent() -> None:
    """Run in a training process before it starts (Linux): have it sent SIGTERM when the worker thread that
    started it ends, however it ends, so that a killed worker leaves no training behind to collide with the
    retry of its trial."""
    _PRCTL(_PR_SET_PDEATHSIG, signal.SIGTERM)


#: Training processes started by :func:`run_training` that are still running.
_RUNNING: set[subprocess.Popen] = set()
_RUNNING_LOCK = threading.Lock()


def run_training(command: list[str], log_path: str | None = None) -> subprocess.CompletedProcess:
    """Run one training command to its end (as ``subprocess.run`` with captured output), known to
    :func:`trainings_end_with_this_process` while it runs.

    :param log_path: append the training's standard output (SB3's logger tables: losses, Q-values,
        epsilon...) to this file, after a line naming the command, instead of capturing it
    """
    log = None
    if log_path is not None:
        os.makedirs(os.path.dirname(log_path) or ".", exist_ok=True)
        log = open(log_path, "a")
        log.write(f"# {shlex.join(command)}  ({time.strftime('%Y-%m-%d %H:%M:%S')})\n")
        log.flush()
    try:
        process = subprocess.Popen(
            command,
            stdout=log if log is not None else subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=_end_with_parent if _PRCTL is not None else None,
        )
        with _RUNNING_LOCK:
            _RUNNING.add(process)
        try:
            stdout, stderr = process.communicate()
        finally:
            with _RUNNING_LOCK:
                _RUNNING.discard(process)
    finally:
        if log is not None:
            log.close()
    return subprocess.CompletedProcess(command, process.returncode, stdout, stderr)


def training_log_path(log_folder: str, algo: str, env: str, seed: int) -> str:
    """Where a suite run's training output goes: ``seed_<s>/<algo>/<env>.train.log``, beside its run
    folders (every sitting and attempt of the run appends to it)."""
    return os.path.join(log_folder, f"seed_{seed}", algo, env.replace("/", "-") + ".train.log")


def open_train_log(path: str) -> IO[str]:
    """A training log for reading as text: ``<env>.train.log``, or gzipped (``.gz``) as a record keeps it."""
    return gzip.open(path, "rt") if path.endswith(".gz") else open(path)


@contextlib.contextmanager
def trainings_end_with_this_process() -> Iterator[None]:
    """Stop the running trainings when the block is left by an error, Ctrl-C or (in the main thread) a
    SIGTERM, rather than leave them running on their own with nobody to record them, and tell the grid's
    workers to start no other cell."""
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGTERM) if in_main_thread else None
    if previous is None:  # a handler not set from Python: restore the default one
        previous = signal.SIG_DFL

    def on_sigterm(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    if in_main_thread:
        signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield
    except BaseException:
        _STOPPING.set()  # before the trainings end: no worker may start another cell
        with _RUNNING_LOCK:
            for process in _RUNNING:
                process.terminate()
        raise
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)


def seed_run_folder(log_folder: str, algo: str, env: str, seed: int) -> str | None:
    """The newest run folder of ``(algo, env, seed)`` in a suite's log folder (seed ``s`` logs to ``seed_<s>``)."""
    return latest_run_folder(os.path.join(log_folder, f"seed_{seed}"), algo, env)


def interrupted_run(algo: str, env: str, seed: int, command: list[str], log_folder: str) -> dict[str, object] | None:
    """The checkpoint record (``progress.json``) of the latest run of ``(algo, env, seed)`` if that run was
    cut off after a checkpoint made by this same command, else None."""
    folder = seed_run_folder(log_folder, algo, env, seed)
    checkpoint = run_checkpoints(folder).latest() if folder else None
    if checkpoint is None or checkpoint.progress.get("run_identity") != run_identity(command[1 + len(TRAIN) :]):
        return None
    return checkpoint.progress


def _run_one(
    algo: str, env: str, seed: int, command: list[str], log_folder: str, resume: bool = False, setting: str = ""
) -> dict[str, object]:
    """Train one cell (from its checkpoint when ``resume`` finds one made by this command) and return its row.

    :param log_folder: the folder whose ``seed_<s>`` the run logs to
    :param setting: the cell's setting, named in its row when there is one
    """
    progress = interrupted_run(algo, env, seed, command, log_folder) if resume else None
    start = time.perf_counter()
    completed = run_training(
        [*command, "--resume"] if progress is not None else command,
        log_path=training_log_path(log_folder, algo, env, seed),
    )
    seconds = time.perf_counter() - start + (progress["wall_seconds"] if progress is not None else 0.0)
    succeeded = completed.returncode == 0
    row: dict[str, object] = dict(algo=algo, env=env, seed=seed, **({"settings": setting} if setting else {}))
    row["status"] = "ok" if succeeded else f"failed ({completed.returncode})"
    folder = seed_run_folder(log_folder, algo, env, seed)
    row.update(_final_evaluation(folder) if succeeded and folder else dict(NO_EVALUATION))
    resumed_at = [*progress["resumed_at"], progress["timesteps"]] if progress is not None else []
    timesteps = row["timesteps"]
    row.update(
        seconds=round(seconds, 1),
        env_steps_per_s=round(timesteps / seconds, 1) if timesteps != "" and seconds > 0 else "",
        resumed_at=" ".join(map(str, resumed_at)),
        run_folder=folder or "",
        command=_display_command(command),
    )
    if completed.returncode != 0:
        print(completed.stderr[-2000:] if completed.stderr else "", file=sys.stderr)
    elif folder and not _STOPPING.is_set():  # a training stopped with the benchmark may end "well", unfinished
        write_text_atomically(os.path.join(folder, ROW_FILE), json.dumps(row, indent=1))
    return row


def finished_runs(rows: Sequence[dict]) -> list[Run]:
    """The learning curves of the rows' finished runs.

    Only the run folder each row names: an interrupted attempt left in the log folder (a run killed
    before ``--resume`` trained it again) would otherwise join its group and cut the curves short.
    """
    from sb3_graphmarl.zoo.plot import load_run

    runs = (load_run(row["run_folder"]) for row in rows if row.get("status") == "ok" and row.get("run_folder"))
    return [run for run in runs if run is not None]


def _display_command(command: Sequence[str]) -> str:
    """The run's command as a row shows it: ``python -m ...``, without the train flags that only split it
    into sittings."""
    return shlex.join(["python", *TRAIN]) + " " + run_identity(command[1 + len(TRAIN) :])


def finished_row(algo: str, env: str, seed: int, command: list[str], log_folder: str) -> dict[str, object] | None:
    """The stored row of the latest run of ``(algo, env, seed)`` if it finished with this same command.

    A finished run with another command (say another ``--num-threads``, which ``--jobs`` sets) is not
    taken, and a warning shows both commands, so that a resume which trains it again says why.
    """
    folder = seed_run_folder(log_folder, algo, env, seed)
    path = os.path.join(folder, ROW_FILE) if folder else ""
    if not folder or not os.path.isfile(path):
        return None
    with open(path) as handle:
        row = json.load(handle)
    wanted = _display_command(command)
    if row.get("command") == wanted:
        return row
    hint = ""
    if _without_threads(str(row.get("command", ""))) == _without_threads(wanted):
        hint = (
            "\n  (only the torch threads differ: --jobs sets --num-threads to cores / jobs; pass the finished "
            "run's thread count K as --train-args \"--num-threads K\" to take it)"
        )
    warnings.warn(
        f"{folder} finished with another command, so it is run again:\n  finished: {row.get('command')}\n"
        f"  now:      {wanted}{hint}",
        stacklevel=2,
    )
    return None


def _without_threads(command: str) -> list[tuple[str, ...]]:
    return [group for group in canonical_arguments(shlex.split(command)) if group[0] != "--num-threads"]


def record_run(row: dict[str, object], log_folder: str, record_folder: str) -> list[str]:
    """Copy the :data:`RECORD_FILES` of the finished run of ``row`` from ``log_folder`` to ``record_folder``,
    and its training log gzipped (``<env>.train.log.gz``: the logger tables of every sitting, from which
    the wall time of each evaluation and the training diagnostics are rebuilt without the log folder).

    :return: the copied files' paths in ``record_folder`` (none for a failed run)
    """
    folder = str(row.get("run_folder") or "")
    if row.get("status") != "ok" or not folder:
        return []
    relative = os.path.relpath(folder, log_folder)
    if relative.startswith(os.pardir):
        raise ValueError(f"run folder {folder!r} is not inside the log folder {log_folder!r}")
    copied = []
    for pattern in RECORD_FILES:
        for source in glob.glob(os.path.join(folder, pattern)):
            target = os.path.join(record_folder, relative, os.path.relpath(source, folder))
            os.makedirs(os.path.dirname(target), exist_ok=True)
            shutil.copyfile(source, target)
            copied.append(target)
    # beside the run folders (training_log_path), under the setting's folder for a suite with settings
    train_log = os.path.join(os.path.dirname(folder), str(row["env"]).replace("/", "-") + ".train.log")
    if os.path.isfile(train_log):
        target = os.path.join(record_folder, os.path.dirname(relative), os.path.basename(train_log)) + ".gz"
        os.makedirs(os.path.dirname(target), exist_ok=True)
        # no name or time in the gzip header: recording the same log again gives the same bytes
        with open(train_log, "rb") as source, open(target, "wb") as raw:
            with gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as packed:
                shutil.copyfileobj(source, packed)
        copied.append(target)
    return copied


def first_step_at(timesteps: np.ndarray, rates: np.ndarray, level: float) -> int | str:
    """The first evaluation step whose rate reaches ``level`` (``""`` when none does)."""
    reached = np.flatnonzero(rates >= level)
    return int(timesteps[reached[0]]) if reached.size else ""


def newest_runs(folder: str) -> dict[tuple[str, ...], str]:
    """``{(setting, seed folder, algo, env): run folder}`` of the newest run (highest ``_k``) of each under
    ``folder``: an earlier attempt beside it (a run killed and trained again) is not counted twice."""
    newest: dict[tuple[str, ...], tuple[int, str]] = {}
    for path in glob.glob(os.path.join(folder, "**", "evaluations.npz"), recursive=True):
        run = os.path.dirname(path)
        parts = os.path.relpath(run, folder).split(os.sep)
        if len(parts) < 3 or not parts[-3].startswith("seed_"):
            continue  # a checkpoint's copy (``<run>/resume/``) or another layout
        env, _, index = parts[-1].rpartition("_")
        key = ("/".join(parts[:-3]), parts[-3], parts[-2], env)
        if index.isdigit() and (key not in newest or int(index) > newest[key][0]):
            newest[key] = (int(index), run)
    return {key: run for key, (_, run) in newest.items()}


def combat_map(env_folder: str) -> str:
    """``graphmarl-Combat-3s5z-v0`` -> ``3s5z``."""
    return env_folder.replace("graphmarl-Combat-", "").replace("-v0", "")


def _final_evaluation(folder: str) -> dict[str, object]:
    path = os.path.join(folder, "evaluations.npz")
    if not os.path.isfile(path):
        return dict(NO_EVALUATION)
    data = np.load(path)
    timesteps = data["timesteps"]
    has_wins = "successes" in data and data["successes"].size
    rates = data["successes"].mean(axis=1) if has_wins else np.full(len(timesteps), np.nan)
    return dict(
        win_rate=round(float(rates[-1]), 3),
        best_win_rate=round(float(rates.max()), 3),
        steps_to_50=first_step_at(timesteps, rates, 0.5),
        steps_to_80=first_step_at(timesteps, rates, 0.8),
        mean_return=round(float(data["results"][-1].mean()), 3),
        timesteps=int(timesteps[-1]),
    )


def markdown_table(rows: Sequence[dict[str, object]]) -> str:
    """Rows as a markdown table (commands in code spans); a column missing from a row (an older row) is empty."""
    keys = list(dict.fromkeys(key for row in rows for key in row))
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for row in rows:
        cells = [f"`{row[key]}`" if key == "command" else str(row.get(key, "")) for key in keys]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------ the study
#: Set when the grid's workers must start no other cell (the benchmark is being stopped).
_STOPPING = threading.Event()
#: Seconds between a worker's heartbeats, and after which a trial without one is taken for dead.
HEARTBEAT_INTERVAL = 60
GRACE_PERIOD = 600
#: How often a killed worker's cell is put back in the queue before it is left failed.
MAX_RETRY = 3


class CellFailed(Exception):
    """A cell's training ended with an error (its trial fails; the next worker to start queues it again)."""


class BenchmarkStopped(KeyboardInterrupt):
    """The benchmark is being stopped: the trial of the cell in hand fails, and its worker ends."""


def default_storage(log_folder: str) -> str:
    """The grid's storage when none is given: ``sqlite:///<log folder>/benchmark.db``."""
    return "sqlite:///" + os.path.join(log_folder, "benchmark.db")


def study_name(suite: Suite, cells: Sequence[Cell]) -> str:
    """The study of a grid: the suite's name and a digest of its cells' commands, so that workers given the
    same suite, overrides and train flags share it, and another grid never joins it."""
    digest = hashlib.sha1("\n".join(cell.key for cell in cells).encode()).hexdigest()[:10]
    return f"{suite.name or 'grid'}-{digest}"


def _sqlite_path(url: str) -> str | None:
    """The file of an ``sqlite:///`` URL (None for another database, or an in-memory one)."""
    prefix = "sqlite:///"
    return url[len(prefix) :] or None if url.startswith(prefix) else None


def _serialize_sqlite_transactions(engine: Any) -> None:
    """Start every transaction of ``engine`` with ``BEGIN IMMEDIATE``, which takes SQLite's write lock at once.

    Optuna hands a queued trial to one worker by reading that it is waiting and marking it running in one
    transaction. Python's sqlite3 opens a transaction only at the first write, so two workers could both read
    "waiting" and both run the cell, in the same run folder. With the lock taken at the start, the second
    reads "running" and takes another trial."""
    from sqlalchemy import event

    @event.listens_for(engine, "begin")
    def _begin_immediate(connection: Any) -> None:
        connection.exec_driver_sql("BEGIN IMMEDIATE")


def open_storage(url: str, heartbeat_interval: int = HEARTBEAT_INTERVAL, grace_period: int = GRACE_PERIOD):
    """The grid's RDB storage at ``url`` (its tables made if need be, even by workers starting at once),
    with heartbeats, and a killed worker's trial queued again (:data:`MAX_RETRY` times at most,
    :class:`~optuna.storages.RetryHeartbeatStaleTrialCallback`).

    :raises ValueError: naming the URL, when it is not an SQLAlchemy URL or its database cannot be opened
    """
    import optuna
    import sqlalchemy.exc

    from sb3_graphmarl.zoo.study import create_rdb_storage, is_rdb_url

    if not is_rdb_url(url):
        raise ValueError(
            f"--storage {url!r}: a benchmark grid needs an SQLAlchemy URL (sqlite:///benchmark.db, "
            "postgresql://user@host/db, ...)"
        )
    if heartbeat_interval < 1 or grace_period <= heartbeat_interval:
        raise ValueError(
            f"the heartbeat interval ({heartbeat_interval} s) must be at least 1 s and shorter than the grace "
            f"period ({grace_period} s)"
        )
    path = _sqlite_path(url)
    sqlite = url.startswith("sqlite")
    # sqlite: wait for a lock held by another worker instead of failing after 5 s; no implicit transactions
    # (see _serialize_sqlite_transactions)
    engine_kwargs = {"connect_args": {"timeout": 120, "isolation_level": None}} if sqlite else None
    try:
        if path is not None:
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        create_rdb_storage(url)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            storage = optuna.storages.RDBStorage(
                url,
                engine_kwargs=engine_kwargs,
                heartbeat_interval=heartbeat_interval,
                grace_period=grace_period,
                heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY),
            )
        if sqlite:
            _serialize_sqlite_transactions(storage.engine)
        return storage
    except (sqlalchemy.exc.SQLAlchemyError, optuna.exceptions.StorageInternalError, ImportError, OSError) as error:
        raise ValueError(f"cannot open the benchmark storage {url!r}: {error}") from error


def open_grid_study(storage: Any, name: str, cells: Sequence[Cell]) -> optuna.Study:
    """The grid study ``name`` in ``storage`` (made if need be), whose grid sampler hands out ``cells``.

    :raises ValueError: when a study of that name holds another grid
    """
    import optuna

    keys = [cell.key for cell in cells]
    sampler = optuna.samplers.GridSampler({CELL_PARAM: list(range(len(keys)))}, seed=0)
    study = optuna.create_study(
        storage=storage, study_name=name, sampler=sampler, direction="maximize", load_if_exists=True
    )
    if "cells" not in study.user_attrs:
        study.set_user_attr("cells", keys)  # workers making it at once write the same
    check_grid(study, keys)
    return study


def check_grid(study: optuna.Study, keys: Sequence[str]) -> None:
    """Refuse a study made for another grid than the cells ``keys`` (its trials number another grid's cells).

    :raises ValueError: naming the study and a cell that differs
    """
    stored = study.user_attrs.get("cells", [])
    if stored != list(keys):
        extra = sorted(set(stored) ^ set(keys))[:2]
        raise ValueError(
            f"the study {study.study_name!r} holds another grid ({len(stored)} cells, not these {len(keys)}; "
            f"differing: {extra}): give another --study-name, or the train flags and overrides it was made with"
        )


def cell_of_trial(trial: optuna.trial.FrozenTrial, keys: Sequence[str]) -> str | None:
    """The cell (its key) a trial runs: from its parameter, or the one it was queued with; None while its
    worker has not asked the sampler yet."""
    index = trial.params.get(CELL_PARAM, (trial.system_attrs.get("fixed_params") or {}).get(CELL_PARAM))
    return keys[index] if index is not None else None


def cell_trials(study: optuna.Study, keys: Sequence[str]) -> dict[str, list[optuna.trial.FrozenTrial]]:
    """The trials of each cell (duplicates refused by :func:`refuse_duplicate` left out), oldest first."""
    from optuna.trial import TrialState

    trials: dict[str, list] = {key: [] for key in keys}
    for trial in study.get_trials(deepcopy=False):
        key = cell_of_trial(trial, keys)
        if key in trials and trial.state != TrialState.PRUNED:
            trials[key].append(trial)
    return trials


def refuse_duplicate(
    study: optuna.Study, trial: optuna.Trial, key: str, keys: Sequence[str], wait: float = 60.0
) -> None:
    """Raise :class:`optuna.TrialPruned` if a trial of lower number holds cell ``key`` (waiting, running or
    complete): the lowest one runs it. Two workers may be handed one cell (a trial asked for while the last
    cells are running, or a cell queued twice); this is what keeps either from running it twice.

    :param wait: seconds to wait for a trial of lower number whose cell is not chosen yet
    """
    import optuna
    from optuna.trial import TrialState

    deadline = time.monotonic() + wait
    while True:
        holding = (TrialState.WAITING, TrialState.RUNNING, TrialState.COMPLETE)
        earlier = [other for other in study.get_trials(deepcopy=False, states=holding) if other.number < trial.number]
        held = [cell_of_trial(other, keys) for other in earlier]
        holder = next((other.number for other, other_key in zip(earlier, held) if other_key == key), None)
        if holder is not None:
            trial.set_user_attr("duplicate_of", holder)
            raise optuna.TrialPruned(f"trial {holder} holds this cell")
        if None not in held or time.monotonic() > deadline:
            return
        time.sleep(0.05)


def open_cells(study: optuna.Study, keys: Sequence[str]) -> list[str]:
    """The cells a worker can take now: those neither finished nor running, that never ran or are queued."""
    from optuna.trial import TrialState

    return [
        key
        for key, trials in cell_trials(study, keys).items()
        if not any(t.state in (TrialState.COMPLETE, TrialState.RUNNING) for t in trials)
        and (not trials or any(t.state == TrialState.WAITING for t in trials))
    ]


def queue_failed_cells(study: optuna.Study, keys: Sequence[str]) -> list[str]:
    """Queue again the cells whose every trial failed (training error, stopped or killed worker)."""
    from optuna.trial import TrialState

    queued = []
    for key, trials in cell_trials(study, keys).items():
        if trials and all(t.state == TrialState.FAIL for t in trials):
            study.enqueue_trial({CELL_PARAM: keys.index(key)}, user_attrs={"retry_of": trials[-1].number})
            queued.append(key)
    return queued


def _objective_value(row: dict[str, object]) -> float:
    """A finished cell's trial value: its final win rate, else its return (the grid optimises nothing)."""
    for key in ("win_rate", "mean_return"):
        value = row.get(key)
        if isinstance(value, (int, float)) and np.isfinite(value):
            return float(value)
    return 0.0


def run_cell_trial(
    trial: optuna.Trial,
    study: optuna.Study,
    cells: dict[str, Cell],
    top_folder: str,
    resume: bool,
    record_folder: str | None,
) -> float:
    """The objective of a grid study: run the cell the sampler gives ``trial`` (or take its finished run with
    ``resume``), keep its row in the trial's user attributes and record it.

    :raises CellFailed: when its training ends with an error
    """
    keys = list(cells)
    key = keys[trial.suggest_categorical(CELL_PARAM, list(range(len(keys))))]
    trial.set_user_attr("command", key)
    refuse_duplicate(study, trial, key, keys)
    if _STOPPING.is_set():
        raise BenchmarkStopped
    cell = cells[key]
    command, folder = list(cell.command), cell.log_folder
    row = finished_row(cell.algo, cell.env, cell.seed, command, folder) if resume else None
    origin = "finished before"
    if row is None:
        row = _run_one(cell.algo, cell.env, cell.seed, command, folder, resume, setting=cell.setting)
        if _STOPPING.is_set():
            raise BenchmarkStopped
        origin = f"{row['seconds']} s"
    trial.set_user_attr("row", row)
    where = f" {cell.setting}" if cell.setting else ""
    print(
        f"{row['algo']} {row['env']}{where} seed {row['seed']}: {row['status']}, win rate {row['win_rate']}, {origin}",
        flush=True,
    )
    if row["status"] != "ok":
        raise CellFailed(f"{key}: {row['status']}")
    if record_folder is not None:
        record_run(row, top_folder, record_folder)
    return _objective_value(row)


def _grid_worker(
    url: str, name: str, cells: Sequence[Cell], top_folder: str, resume: bool, record_folder: str | None,
    heartbeat_interval: int, grace_period: int, errors: list[BaseException],
) -> None:
    """One worker of the grid: take cells until none is left to take (or the benchmark stops)."""
    import optuna

    try:
        study = open_grid_study(open_storage(url, heartbeat_interval, grace_period), name, cells)
        by_key = {cell.key: cell for cell in cells}
        keys = list(by_key)
        while not _STOPPING.is_set():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                optuna.storages.fail_stale_trials(study)  # a killed worker's cell goes back in the queue
            if not open_cells(study, keys):
                return
            study.optimize(
                lambda trial: run_cell_trial(trial, study, by_key, top_folder, resume, record_folder),
                n_trials=1,
                catch=(CellFailed,),
            )
    except BenchmarkStopped:
        pass
    except BaseException as error:  # noqa: BLE001 - handed to the main thread, which raises it
        errors.append(error)
        _STOPPING.set()


def grid_rows(study: optuna.Study, keys: Sequence[str]) -> list[dict[str, object]]:
    """The rows of the grid's cells that ended, in grid order: a finished cell's row, else its last failed one."""
    from optuna.trial import TrialState

    rows = []
    for trials in cell_trials(study, keys).values():
        done = [t for t in trials if t.state == TrialState.COMPLETE and "row" in t.user_attrs]
        failed = [t for t in trials if t.state == TrialState.FAIL and "row" in t.user_attrs]
        if done or failed:
            rows.append((done or failed)[-1].user_attrs["row"])
    return rows


def run_suite(
    suite: Suite,
    log_folder: str,
    jobs: int = 1,
    extra_args: Sequence[str] = (),
    resume: bool = False,
    record_folder: str | None = None,
    checkpoint_every: int | None = None,
    storage: str | None = None,
    name: str | None = None,
    heartbeat_interval: int = HEARTBEAT_INTERVAL,
    grace_period: int = GRACE_PERIOD,
) -> list[dict[str, object]]:
    """Work on the grid of ``suite`` with ``jobs`` workers until no cell is left to take; return the rows of
    the grid's cells that ended (here or in other workers), in grid order.

    :param resume: go on with the runs cut off after a checkpoint, and take runs finished before the study
        from their folders
    :param record_folder: where :func:`record_run` copies each finished run as soon as its row is known
    :param checkpoint_every: env steps between checkpoints of each run (0: none; None: the suite's)
    :param storage: the study's SQLAlchemy URL (default: :func:`default_storage`)
    :param name: the study's name (default: :func:`study_name`)
    :param heartbeat_interval: seconds between the heartbeats of a running trial
    :param grace_period: seconds without a heartbeat after which a running trial's worker is taken for dead
    """
    import optuna

    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    cells = grid_cells(suite, log_folder, extra_args, checkpoint_every)
    url = storage or default_storage(log_folder)
    name = name or study_name(suite, cells)
    optuna.logging.set_verbosity(optuna.logging.ERROR)  # each cell's end is printed, a failed one's error too
    study = open_grid_study(open_storage(url, heartbeat_interval, grace_period), name, cells)
    keys = [cell.key for cell in cells]
    queue_failed_cells(study, keys)
    _STOPPING.clear()
    errors: list[BaseException] = []
    ended = [threading.Event() for _ in range(jobs)]

    def work(k: int) -> None:
        try:
            _grid_worker(url, name, cells, log_folder, resume, record_folder, heartbeat_interval, grace_period, errors)
        finally:
            ended[k].set()

    started = []
    try:
        with trainings_end_with_this_process():
            for k in range(jobs):
                threading.Thread(target=work, args=(k,), name=f"grid worker {k}").start()
                started.append(ended[k])
            for event in started:
                # Not Thread.join: a signal interrupting it can leave the thread taken for ended.
                while not event.wait(0.2):
                    pass
    finally:
        for event in started:  # stopped: their trainings were stopped, so they end soon
            event.wait()
    if errors:
        raise errors[0]
    return grid_rows(study, keys)


def _trial_state(trials: Sequence[optuna.trial.FrozenTrial]) -> str:
    """Where a cell stands in its study."""
    from optuna.trial import TrialState

    by_state = {trial.state: trial for trial in trials}  # the newest of each state
    if TrialState.COMPLETE in by_state:
        return "finished"
    if TrialState.RUNNING in by_state:
        trial = by_state[TrialState.RUNNING]
        return f"running (trial {trial.number}, since {trial.datetime_start:%Y-%m-%d %H:%M})"
    if TrialState.WAITING in by_state:
        return "queued again"
    if TrialState.FAIL in by_state:
        row = by_state[TrialState.FAIL].user_attrs.get("row")
        return str(row["status"]) if row else "stopped"
    return "not started"


def load_grid_study(url: str, name: str, keys: Sequence[str]) -> optuna.Study | None:
    """The study ``name`` of the grid of cells ``keys`` if the storage at ``url`` holds it, without creating
    either.

    :raises ValueError: naming the URL, when it cannot be opened; or when the study holds another grid
    """
    import optuna
    import sqlalchemy.exc

    path = _sqlite_path(url)
    if path is not None and not os.path.isfile(path):
        return None
    try:
        storage = optuna.storages.RDBStorage(url, skip_table_creation=True)
        study = optuna.load_study(study_name=name, storage=storage)
    except KeyError:
        return None
    except (sqlalchemy.exc.SQLAlchemyError, optuna.exceptions.StorageInternalError, ImportError) as error:
        raise ValueError(f"cannot open the benchmark storage {url!r}: {error}") from error
    check_grid(study, keys)
    return study


def suite_status(
    suite: Suite,
    log_folder: str,
    extra_args: Sequence[str] = (),
    checkpoint_every: int | None = None,
    storage: str | None = None,
    name: str | None = None,
) -> list[dict[str, object]]:
    """Where each cell of the grid stands, read from its study: ``finished`` (with its final win rate and
    return), ``running`` (since when), ``queued again``, ``failed (...)`` or ``not started``; a cell the
    study has not seen that finished before it (what ``--resume`` takes) is ``finished before``. The
    ``checkpoint`` column is the env step of the checkpoint its latest run folder holds from this command."""
    if storage is not None:
        from sb3_graphmarl.zoo.study import is_rdb_url

        if not is_rdb_url(storage):
            raise ValueError(f"--storage {storage!r}: a benchmark grid needs an SQLAlchemy URL")
    cells = grid_cells(suite, log_folder, extra_args, checkpoint_every)
    keys = [cell.key for cell in cells]
    study = load_grid_study(storage or default_storage(log_folder), name or study_name(suite, cells), keys)
    trials = cell_trials(study, keys) if study is not None else {key: [] for key in keys}
    rows = []
    for cell in cells:
        command = list(cell.command)
        row: dict[str, object] = dict(algo=cell.algo, env=cell.env, seed=cell.seed)
        if cell.setting:
            row["settings"] = cell.setting
        state, result = _trial_state(trials[cell.key]), None
        finished = [t for t in trials[cell.key] if t.state.name == "COMPLETE"]
        if finished:
            result = finished[-1].user_attrs.get("row")
        elif state == "not started":
            result = finished_row(cell.algo, cell.env, cell.seed, command, cell.log_folder)
            state = "finished before" if result is not None else state
        progress = interrupted_run(cell.algo, cell.env, cell.seed, command, cell.log_folder)
        row.update(
            state=state,
            win_rate=result.get("win_rate", "") if result else "",
            mean_return=result.get("mean_return", "") if result else "",
            checkpoint=progress["timesteps"] if progress is not None and not finished else "",
        )
        rows.append(row)
    return rows


def benchmark_command(argv: Sequence[str] | None = None) -> list[dict[str, object]]:
    """``python -m sb3_graphmarl.zoo benchmark --suite small --jobs 2 -f bench_logs -o results``."""
    from sb3_graphmarl.zoo.plot import plot_learning_curves, write_csv

    parser = argparse.ArgumentParser(
        prog="python -m sb3_graphmarl.zoo benchmark", description=__doc__.split("\n")[0].replace("``", "")
    )
    parser.add_argument("--suite", default="smoke", choices=sorted(SUITES))
    parser.add_argument("--algos", nargs="+", default=None, help="override the suite's algorithms")
    parser.add_argument("--envs", nargs="+", default=None, help="override the suite's envs")
    parser.add_argument("--seeds", nargs="+", type=int, default=None, help="override the suite's seeds")
    parser.add_argument("--settings", nargs="+", default=None, help="keep these of the suite's variants (by name)")
    parser.add_argument("-n", "--n-timesteps", type=int, default=None, help="override the suite's budget")
    parser.add_argument("--quick", action="store_true", help="one seed, at most 2000 steps per run")
    parser.add_argument("--jobs", type=int, default=1, help="workers of this process (one training each)")
    parser.add_argument("-f", "--log-folder", default="benchmark_logs")
    parser.add_argument(
        "-o", "--output", default=None, help="stem of the .md/.csv/.png outputs (default: <log folder>/benchmark_results)"
    )
    parser.add_argument("--train-args", default="", help="extra train flags, quoted (e.g. \"--eval-freq 5000\")")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="go on with the runs cut off after a checkpoint; take runs finished before the study from their folders",
    )
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=None,
        metavar="K",
        help="env steps between checkpoints of each run (0: none; default: the suite's, 100k for the long ones)",
    )
    parser.add_argument(
        "--record", default=None, metavar="DIR", help="copy each finished run's row, evaluations and config to DIR"
    )
    parser.add_argument(
        "--status", action="store_true", help="train nothing: show where each cell stands, from the study"
    )
    parser.add_argument(
        "--storage", default=None, metavar="URL",
        help="SQLAlchemy URL of the grid's study, shared by its workers (default: sqlite:///<log folder>/benchmark.db)",
    )
    parser.add_argument("--study-name", default=None, help="the grid's study (default: <suite>-<digest of its cells>)")
    parser.add_argument(
        "--heartbeat-interval", type=int, default=HEARTBEAT_INTERVAL, metavar="S",
        help="seconds between the heartbeats of a worker's running cell",
    )
    parser.add_argument(
        "--grace-period", type=int, default=GRACE_PERIOD, metavar="S",
        help="seconds without a heartbeat after which a cell's worker is taken for dead and the cell queued again",
    )
    args = parser.parse_args(argv)
    if args.output is None:
        args.output = os.path.join(args.log_folder, "benchmark_results")

    base = SUITES[args.suite]
    names = [setting.name for setting in base.settings]
    unknown = sorted(set(args.settings or ()) - set(names))
    if unknown:
        parser.error(f"--settings {unknown} are not variants of the suite {args.suite!r} (it has {names})")
    suite = replace(
        base,
        algos=tuple(args.algos or base.algos),
        envs=tuple(args.envs or base.envs),
        seeds=tuple(args.seeds if args.seeds is not None else base.seeds),
        n_timesteps=args.n_timesteps or base.n_timesteps,
        settings=tuple(s for s in base.settings if args.settings is None or s.name in args.settings),
    )
    check_suite(suite)
    if args.quick:
        suite = suite.quick()
    train_args = shlex.split(args.train_args)
    if "--num-threads" not in train_args:
        # parallel runs share the cores: oversubscribed torch threads slow small ops down many times
        train_args += ["--num-threads", str(max(1, (os.cpu_count() or 1) // max(args.jobs, 1)))]
    if args.status:
        rows = suite_status(suite, args.log_folder, train_args, args.checkpoint_every, args.storage, args.study_name)
        print(markdown_table(rows), end="")
        return rows
    rows = run_suite(
        suite,
        args.log_folder,
        args.jobs,
        train_args,
        resume=args.resume,
        record_folder=args.record,
        checkpoint_every=args.checkpoint_every,
        storage=args.storage,
        name=args.study_name,
        heartbeat_interval=args.heartbeat_interval,
        grace_period=args.grace_period,
    )
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    write_csv(rows, f"{args.output}.csv")
    with open(f"{args.output}.md", "w") as handle:
        handle.write(f"Suite `{args.suite}`: {suite}\n\n" + markdown_table(rows))
    print(f"results: {args.output}.md, {args.output}.csv")
    runs = finished_runs(rows)
    if runs:
        metric = plot_learning_curves(runs, f"{args.output}.png", table=f"{args.output}_curves.csv")
        print(f"learning curves: {args.output}.png")
        if metric == "win":  # returns too: they separate methods long before any wins do
            plot_learning_curves(
                runs, f"{args.output}_return.png", metric="return", table=f"{args.output}_return_curves.csv"
            )
            print(f"return curves: {args.output}_return.png")
    return rows


def check_suite(suite: Suite) -> None:
    """Refuse a grid naming an algorithm the zoo does not train or an env id gymnasium does not know.

    :raises ValueError: naming the culprit and the valid choices
    """
    import graphmarl_envs  # noqa: F401  (registers the graphmarl/ ids)
    import gymnasium as gym

    unknown = [algo for algo in suite.algos if algo not in ALGORITHMS]
    if unknown:
        raise ValueError(f"unknown algorithm(s) {unknown}; the zoo trains {sorted(ALGORITHMS)}")
    missing = [env for env in suite.envs if env not in gym.registry]
    if missing:
        known = sorted(env for env in gym.registry if env.startswith("graphmarl/"))
        raise ValueError(f"unknown env id(s) {missing}; the zoo's envs are {known}")
    if not suite.seeds:
        raise ValueError("the grid has no seeds")
