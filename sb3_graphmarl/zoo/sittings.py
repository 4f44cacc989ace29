"""Run folders and sittings: how one zoo run spans several processes (``train --checkpoint-every K`` and
``--resume``).

A run's folder is RL Zoo's ``<log folder>/<algo>/<env>_<id>/``; its checkpoints live in its ``resume/``
folder (:class:`~sb3_graphmarl.common.checkpoints.CheckpointFolder`: ``step_<k>/`` and ``progress.json``).
A sitting is one process training the run: the first starts it, each ``--resume`` takes the newest run of
the algorithm and env on from its checkpoint, if the checkpoint was made by the same command
(:func:`run_identity`, compared with :func:`same_run`). :class:`RunSittings` keeps what goes on across
sittings (the team steps resumed at, training and wall seconds) and writes it in ``progress.json``:

``run_identity``, ``setup`` (what the command resolved to: :func:`run_setup`), ``checkpoint_every``,
``timesteps`` (team steps), ``training_seconds``, ``wall_seconds``, ``resumed_at``, ``evaluation`` (the
evaluation record so far) and ``monitor_bytes`` (where the monitor file stood), beside the ``checkpoint``
key the checkpoint folder adds.

The same command can resolve to another run after the code or a hyperparameter file changed (a default of
the env, a preset's value, an entry of ``zoo/<algo>.yml``): the resumed sitting would then train on with
settings of its own while its record shows one run. So a sitting also compares the setup, and refuses a
checkpoint whose setup differs, naming each difference.
"""

from __future__ import annotations

import glob
import os
import re
import shlex
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_graphmarl.common.checkpoints import Checkpoint, CheckpointFolder

#: ``train``'s own flags (not RL Zoo's), with whether each takes a value. They decide how a run is split
#: into sittings, not what it trains.
SITTING_FLAGS: dict[str, bool] = {"--checkpoint-every": True, "--resume": False}
#: Folder of a run's checkpoints for ``--resume``, inside its run folder.
RESUME_FOLDER = "resume"


def latest_run_folder(log_folder: str, algo: str, env: str) -> str | None:
    """The newest RL Zoo run folder of ``algo`` on ``env`` under ``log_folder``."""
    folders = glob.glob(os.path.join(log_folder, algo, env.replace("/", "-") + "_[0-9]*"))
    return max(folders, key=lambda path: int(path.rpartition("_")[2])) if folders else None


def run_checkpoints(run_folder: str) -> CheckpointFolder:
    """The checkpoints (``--checkpoint-every``) of the RL Zoo run in ``run_folder``."""
    return CheckpointFolder(os.path.join(run_folder, RESUME_FOLDER))


def take_option(argv: Sequence[str], flag: str, takes_value: bool = True) -> tuple[str | None, list[str]]:
    """Take ``flag`` (``flag value``, ``flag=value``, or the bare switch) out of ``argv``.

    :return: its value (``""`` for a switch that is there), None when absent, and the other arguments
    """
    rest, value, args = [], None, list(argv)
    while args:
        arg = args.pop(0)
        if arg == flag:
            if takes_value and not args:
                raise ValueError(f"{flag} needs a value")
            value = args.pop(0) if takes_value else ""
        elif takes_value and arg.startswith(flag + "="):
            value = arg.split("=", 1)[1]
        else:
            rest.append(arg)
    return value, rest


def split_sitting_flags(argv: Sequence[str]) -> tuple[dict[str, str | None], list[str]]:
    """The values of the :data:`SITTING_FLAGS` in ``argv`` (as :func:`take_option` gives them) and the rest."""
    values, rest = {}, list(argv)
    for flag, takes_value in SITTING_FLAGS.items():
        values[flag], rest = take_option(rest, flag, takes_value)
    return values, rest


def run_identity(argv: Sequence[str]) -> str:
    """``train``'s ``argv`` without the :data:`SITTING_FLAGS`, as one string: the same run, whichever sitting
    trains it. It keeps the order it was given in (records show the command as typed); compare two with
    :func:`same_run`."""
    return shlex.join(split_sitting_flags(argv)[1])


#: A command-line value such as ``-5`` or ``-.5``, which argparse reads as a value, not as an option.
NEGATIVE_NUMBER = re.compile(r"^-\.?\d")


def _is_option(arg: str) -> bool:
    return arg.startswith("-") and not NEGATIVE_NUMBER.match(arg)


def canonical_arguments(argv: Sequence[str]) -> list[tuple[str, ...]]:
    """``argv`` as argparse reads it, whatever the order of its options: each option with its values
    (``--flag=value`` as ``--flag value``), sorted by option. Repeated options keep their order (the last
    one wins), and so do the values of an option, unless they are ``key:value`` pairs of distinct keys
    (``-params``, ``--env-kwargs``), whose order does not matter."""
    groups: list[list[str]] = []
    for arg in argv:
        if _is_option(arg):
            groups.append(arg.split("=", 1) if arg.startswith("--") else [arg])
        elif groups:
            groups[-1].append(arg)
        else:
            groups.append(["", arg])  # values before any option
    canonical = []
    for option, *values in groups:
        keys = [value.partition(":")[0] for value in values]
        if all(":" in value for value in values) and len(set(keys)) == len(keys):
            values = sorted(values)
        canonical.append((option, *values))
    return sorted(canonical, key=lambda group: group[0])


def same_run(identity: str, other: str) -> bool:
    """Whether two :func:`run_identity` strings (one may be recorded by an older version, which kept the
    order too) name the same run: the same arguments, in any order."""
    return canonical_arguments(shlex.split(identity)) == canonical_arguments(shlex.split(other))


#: Memory addresses in a ``repr`` (functions, objects): they differ from process to process.
_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")


def run_setup(hyperparams: dict[str, Any], env_options: dict[str, Any]) -> dict[str, dict[str, str]]:
    """What a run's command resolved to, as a checkpoint keeps it: the hyperparameters given to the
    algorithm (its zoo entry, ``-params`` and its profile expanded) and the env's options (its
    constructor's arguments, defaults filled in), each value as its ``repr``."""

    def shown(values: dict[str, Any]) -> dict[str, str]:
        return {str(key): _ADDRESS.sub("", repr(value)) for key, value in sorted(values.items())}

    return {"hyperparams": shown(hyperparams), "env": shown(env_options)}


def setup_differences(before: dict[str, dict[str, str]], now: dict[str, dict[str, str]]) -> list[str]:
    """Each setting on which two :func:`run_setup` records differ, as ``part key: before -> now``."""
    lines = []
    for part in sorted(set(before) | set(now)):
        old, new = before.get(part, {}), now.get(part, {})
        for key in sorted(set(old) | set(new)):
            if old.get(key) != new.get(key):
                lines.append(f"{part} {key}: {old.get(key, '(not set)')} -> {new.get(key, '(not set)')}")
    return lines


def resumed_seed(seed: int | None, step: int) -> int | None:
    """The seed of a sitting that resumes a run of ``seed`` at ``step``: new random streams (not the first
    sitting's again), and the same ones each time that checkpoint is resumed."""
    if seed is None:
        return None
    return int(np.random.SeedSequence([seed, step]).generate_state(1)[0] % 2**31)


class RunSittings:
    """What one run carries from sitting to sitting, and what its checkpoints keep.

    :param run_identity: the training command without its sitting flags; a checkpoint is resumed only by
        the command that made it (its arguments in any order, :func:`same_run`)
    :param checkpoint_every: team steps between checkpoints (0: none; a resumed run keeps the interval it
        was checkpointed at)
    """

    def __init__(self, run_identity: str = "", checkpoint_every: int = 0) -> None:
        self.run_identity = run_identity
        self.checkpoint_every = checkpoint_every
        #: What the command resolved to (:func:`run_setup`), once known (:meth:`check_setup`)
        self.setup: dict[str, dict[str, str]] | None = None
        #: The checkpoint this sitting resumes from (None: a new run)
        self.resumed_from: Checkpoint | None = None
        #: Team steps at which this run was resumed, over all its sittings
        self.resumed_at: list[int] = []
        #: Seconds spent in ``learn``, over all sittings (up to the checkpoint for the earlier ones)
        self.training_seconds = 0.0
        self._earlier_wall_seconds = 0.0
        self._created = self._training_start = time.perf_counter()

    def take_over_newest_run(self, log_folder: str, algo: str, env: str) -> str | None:
        """Make this sitting the next one of the newest run of ``algo`` on ``env`` under ``log_folder``, if
        that run has a checkpoint.

        :return: the run folder taken over (None: no checkpointed run, a new run starts)
        :raises ValueError: the checkpoint was made by another command
        """
        folder = latest_run_folder(log_folder, algo, env)
        checkpoint = run_checkpoints(folder).latest() if folder else None
        if checkpoint is None:
            return None
        made_by = checkpoint.progress.get("run_identity")
        if made_by is None or not same_run(made_by, self.run_identity):
            raise ValueError(
                f"--resume: the checkpoint in {checkpoint.folder} was made by another command, so it cannot be "
                f"taken on by this one:\n  checkpoint: {made_by}\n  now:        {self.run_identity}\n"
                f"run that command again, or move the run folder {folder} away to start anew"
            )
        self.resumed_from = checkpoint
        self.resumed_at = [*checkpoint.progress["resumed_at"], checkpoint.progress["timesteps"]]
        self._earlier_wall_seconds = checkpoint.progress["wall_seconds"]
        if not self.checkpoint_every:  # the run keeps its checkpoints: a resumed sitting can be cut off too
            self.checkpoint_every = checkpoint.progress.get("checkpoint_every", 0)
        return folder

    def check_setup(self, setup: dict[str, dict[str, str]]) -> None:
        """Keep what this sitting's command resolved to, for its checkpoints; a resumed sitting also
        compares it with the checkpoint's (checkpoints made before setups were kept are not compared).

        :raises ValueError: the checkpoint's run was set up otherwise, with each difference
        """
        self.setup = setup
        before = self.resumed_from.progress.get("setup") if self.resumed_from is not None else None
        differences = setup_differences(before, setup) if before is not None else []
        if differences:
            raise ValueError(
                f"--resume: the checkpoint in {self.resumed_from.folder} was made by the same command set up "
                "otherwise (the code or a hyperparameter file changed since), so this sitting would train "
                "another run:\n  " + "\n  ".join(differences) + "\ngo back to the code and files the run was made with, "
                "or move the run folder away to start anew"
            )

    def start_training(self) -> None:
        """Start the training clock of this sitting (going on from the checkpoint's seconds)."""
        self._training_start = time.perf_counter()
        if self.resumed_from is not None:
            self.training_seconds = self.resumed_from.progress["training_seconds"]

    def end_training(self) -> None:
        """Add this sitting's training time."""
        self.training_seconds += time.perf_counter() - self._training_start

    def progress(
        self, timesteps: int, evaluation: dict[str, Any] | None, monitor_bytes: int | None
    ) -> dict[str, Any]:
        """What a checkpoint keeps besides the model and buffer (``progress.json``), during training.

        :param timesteps: team steps trained
        :param evaluation: the evaluation record so far (None: no evaluation)
        :param monitor_bytes: the length of the training monitor file (None: none written)
        """
        return {
            "run_identity": self.run_identity,
            "setup": self.setup,
            "checkpoint_every": self.checkpoint_every,
            "timesteps": timesteps,
            "training_seconds": self.training_seconds + time.perf_counter() - self._training_start,
            # This sitting's wall time so far (set-up included) and the earlier sittings' up to their checkpoint
            "wall_seconds": self._earlier_wall_seconds + time.perf_counter() - self._created,
            "resumed_at": self.resumed_at,
            "evaluation": evaluation,
            "monitor_bytes": monitor_bytes,
        }
