"""Resumable training: a run's model and replay buffer saved at intervals, so that a run longer than one
sitting, or one cut off by a crash, goes on from where it was saved instead of from the start.

A checkpoint folder holds ``step_<k>/`` (``model.zip``, and ``replay_buffer.pkl`` for models with one) and
``progress.json``, written last and atomically, which names the complete step folder and carries the
caller's own record (settings, seconds, evaluations...). A crash while saving thus leaves the previous
checkpoint named, and an older step folder is removed only once a newer one is named.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sb3_graphmarl.common.atomic import write_text_atomically

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

#: The file of a checkpoint folder naming its complete step folder.
PROGRESS_FILE = "progress.json"
MODEL_FILE = "model.zip"
REPLAY_BUFFER_FILE = "replay_buffer.pkl"


@dataclass(frozen=True)
class Checkpoint:
    """One saved point of a run.

    :param folder: the step folder (``step_<k>``)
    :param progress: the record saved with it (the caller's keys, and ``checkpoint``: the step folder's name)
    """

    folder: Path
    progress: dict[str, Any]

    def load(self, algorithm_class: type[BaseAlgorithm], env: Any = None, **kwargs: Any) -> BaseAlgorithm:
        """The saved model (``algorithm_class.load(..., env=env, **kwargs)``) with its replay buffer, if saved.

        The buffer's unfinished episodes are dropped by the algorithms' ``load_replay_buffer`` (the worlds
        restart from a reset).
        """
        model = algorithm_class.load(self.folder / MODEL_FILE, env=env, **kwargs)
        buffer_path = self.folder / REPLAY_BUFFER_FILE
        if buffer_path.is_file():
            model.load_replay_buffer(buffer_path)  # type: ignore[attr-defined]
        return model


class CheckpointFolder:
    """The checkpoints of one run, newest named by ``progress.json``.

    :param path: the folder (created by the first :meth:`save`)
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def latest(self) -> Checkpoint | None:
        """The checkpoint ``progress.json`` names, or None when nothing was saved yet."""
        progress_path = self.path / PROGRESS_FILE
        if not progress_path.is_file():
            return None
        progress = json.loads(progress_path.read_text())
        folder = self.path / progress["checkpoint"]
        if not (folder / MODEL_FILE).is_file():
            raise FileNotFoundError(f"{progress_path} names {folder}, which holds no {MODEL_FILE}")
        return Checkpoint(folder, progress)

    def save(self, model: BaseAlgorithm, progress: dict[str, Any]) -> Checkpoint:
        """Save ``model`` (and its replay buffer) as ``step_<num_timesteps>``, then name it in ``progress.json``
        with ``progress``, then remove the older step folders.

        :param model: the model being trained
        :param progress: JSON-serialisable record kept with the checkpoint
        :return: the new checkpoint
        """
        folder = self.path / f"step_{model.num_timesteps}"
        model.save(folder / MODEL_FILE)
        if hasattr(model, "save_replay_buffer") and getattr(model, "replay_buffer", None) is not None:
            model.save_replay_buffer(folder / REPLAY_BUFFER_FILE)
        progress = {**progress, "checkpoint": folder.name}
        write_text_atomically(self.path / PROGRESS_FILE, json.dumps(progress, indent=1))
        for stale in self.path.glob("step_*"):
            if stale != folder:
                shutil.rmtree(stale)
        return Checkpoint(folder, progress)

    def remove(self) -> None:
        """Delete the folder (once the run has finished and saved its final model)."""
        shutil.rmtree(self.path, ignore_errors=True)
