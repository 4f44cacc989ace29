"""rl_zoo3's ExperimentManager, building joint multi-agent envs and evaluating win rates.

Why :meth:`GraphMARLExperimentManager.create_envs` is overridden rather than hooked through
``env_wrapper`` / ``vec_env_class``: RL Zoo builds ``make_vec_env(gym id)``, a ``DummyVecEnv`` of
single-world ``JointEnv``s stepped one by one in Python. ``make_joint_vec_env`` instead steps every world
of a built-in simulator in one compiled call (``BatchedJointVecEnv``) and falls back to a
``DummyVecEnv``/``SubprocVecEnv`` for third-party joint ids. Neither hook can swap the VecEnv class for
one that takes the env id rather than a list of factories, so the manager builds the env itself and
keeps RL Zoo's layout: a monitor CSV in the run folder, ``vec_env_wrapper`` and ``normalize`` applied
on top. A hyperparameter file that sets ``env_wrapper`` (a per-world ``gym.Wrapper``) gets RL Zoo's
own path, since a batched simulator has no per-world env to wrap.

Evaluation uses the zoo's :mod:`~sb3_graphmarl.zoo.callbacks`: greedy test episodes with win/success
rates, plus one last evaluation when training ends.

The shared-layout algorithms (the classes that declare ``layout = "shared"``: HGAT-PPO and its MLP
baseline) get ``make_shared_vec_env`` instead (:func:`~sb3_graphmarl.zoo.envs.make_zoo_vec_env`), one slot
per agent, with the entry's ``layout_kwargs``. SB3 then counts agent-steps, and one episode per agent; the
manager keeps the zoo's units those of the joint layout: ``n_timesteps`` (``-n``) and ``--eval-freq``
count team steps (``-n`` is multiplied by the team size ``N`` before ``learn``), and ``evaluations.npz``
holds one record per *team* episode at team-step ``timesteps``, so curves of both layouts share one
x-axis. ``--eval-episodes`` counts team episodes.

Runs longer than one sitting (``train --checkpoint-every K`` and ``--resume``, see
:mod:`~sb3_graphmarl.zoo.sittings`): every K team steps the model, its replay buffer and the evaluations
so far are saved in ``<run folder>/resume/`` (removed once the run has trained all its steps). With
``--resume``, the newest run of the algorithm and env under ``-f``, if it has such a checkpoint, is taken
on in its own folder: the model and buffer are loaded, the step counter, exploration schedule and
evaluation record go on from the checkpoint, the monitor file goes on from where it stood at the
checkpoint (the episodes the cut-off sitting finished after it are dropped), and the run's config files
are kept. The worlds restart from a reset and the random streams are seeded anew from the run's seed and
the step resumed at, so a resumed run is reproducible but is not the uninterrupted run;
``progress.json`` and the summary list where it resumed.

"""

from __future__ import annotations

import contextlib
import io
import os
import pprint
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from graphmarl_envs.registry import resolved_options
from rl_zoo3.callbacks import SaveVecNormalizeCallback
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack

from sb3_graphmarl.adapters import EPISODE_INFO_KEYS, EpisodeStatsVecMonitor
from sb3_graphmarl.common.checkpoints import MODEL_FILE
from sb3_graphmarl.zoo.callbacks import FinalEvalCallback, ResumeCheckpointCallback, TeamEvalCallback
from sb3_graphmarl.zoo.config import (
    check_hyperparams,
    evaluate_kwargs_string,
    expand_profile,
    load_hyperparams_file,
)
from sb3_graphmarl.zoo.envs import make_zoo_vec_env
from sb3_graphmarl.zoo.registration import (
    SHARED_LAYOUT_ALGOS,
    ZOO_ALGOS,
    hyperparams_file,
    merge_policy_kwargs,
)
from sb3_graphmarl.zoo.sittings import RunSittings, resumed_seed, run_checkpoints, run_setup

if TYPE_CHECKING:
    import optuna


class GraphMARLExperimentManager(ExperimentManager):
    """ExperimentManager for the zoo's algorithms on multi-agent envs (joint or shared layout).

    Differences from RL Zoo's: the default hyperparameter file is the packaged ``zoo/<algo>.yml``;
    envs come from :func:`~sb3_graphmarl.zoo.envs.make_zoo_vec_env`, on the layout the algorithm's class
    declares (see the module docstring); evaluation reports win/success rates of team episodes and runs once
    more at the end of training; after saving, a summary (win rate, time, paths) is printed; runs can be
    checkpointed and resumed (:attr:`sittings`, see the module docstring); the hyperparameters printed before training show
    the budget trained, and ``--verbose 0`` silences rl_zoo3's own messages.

    Takes the arguments of :class:`rl_zoo3.exp_manager.ExperimentManager`, and:

    :param checkpoint_every: team steps between checkpoints in ``<run folder>/resume/`` (0: none; a resumed
        run keeps the interval it was checkpointed at)
    :param resume: take the newest run of this algorithm and env on from its checkpoint, if it has one
        (else a new run starts)
    :param run_identity: the training command without its sitting flags; a checkpoint is resumed only by
        the command that made it (its arguments in any order, :func:`~sb3_graphmarl.zoo.sittings.same_run`)
    """

    def __init__(
        self, *args: Any, checkpoint_every: int = 0, resume: bool = False, run_identity: str = "", **kwargs: Any
    ) -> None:
        algo = kwargs["algo"] if "algo" in kwargs else args[1]
        if not kwargs.get("config") and algo in ZOO_ALGOS:
            kwargs["config"] = str(hyperparams_file(algo))
        super().__init__(*args, **kwargs)
        #: The seed the command gave (a resumed sitting draws its own streams from it), for the summary
        self.command_seed = self.seed
        #: The run's sittings: the checkpoint resumed from, the steps resumed at, seconds over all sittings
        self.sittings = RunSittings(run_identity, checkpoint_every)
        self.eval_callback: FinalEvalCallback | None = None
        self._train_monitor: EpisodeStatsVecMonitor | None = None
        if resume and not self.optimize_hyperparameters:
            self._take_over_newest_run()
        self.shared_layout = algo in SHARED_LAYOUT_ALGOS
        #: ``make_shared_vec_env`` options of the entry (``layout_kwargs``), for the shared-layout algorithms
        self.layout_kwargs: dict[str, Any] = {}
        #: SB3 steps per team step: the team size on the shared layout (known once the env exists), else 1
        self.agents_per_team = 1

    def _take_over_newest_run(self) -> None:
        """Make this sitting the newest run's next one if that run has a checkpoint (from the same command)."""
        folder = self.sittings.take_over_newest_run(self.log_folder, self.algo, str(self.env_name))
        checkpoint = self.sittings.resumed_from
        if folder is None or checkpoint is None:
            if self.verbose > 0:
                print(f"--resume: no checkpointed run of {self.algo} on {self.env_name} in {self.log_path}; "
                      "a new run starts")
            return
        self.save_path, self.params_path = folder, os.path.join(folder, str(self.env_name))
        self.seed = resumed_seed(self.seed, checkpoint.progress["timesteps"])
        if self.verbose > 0:
            print(f"--resume: {folder} goes on from team step {checkpoint.progress['timesteps']} ({checkpoint.folder})")

    def _rl_zoo_messages(self) -> contextlib.AbstractContextManager:
        """Where what rl_zoo3 prints goes: rl_zoo3 prints some of its messages whatever the verbosity, so at
        ``--verbose 0`` they go nowhere, and a run prints only its progress bar and its summary."""
        return contextlib.redirect_stdout(io.StringIO()) if self.verbose == 0 else contextlib.nullcontext()

    def setup_experiment(self) -> tuple[BaseAlgorithm, dict[str, Any]] | None:
        """RL Zoo's setup; a resumed run loads the checkpoint's model and replay buffer instead of a new model."""
        resumed_from = self.sittings.resumed_from
        if resumed_from is not None:
            # RL Zoo's continue-training path, which also loads the replay buffer beside the model.
            self.trained_agent = str(resumed_from.folder / MODEL_FILE)
            self.continue_training = True
        with self._rl_zoo_messages():
            result = super().setup_experiment()
        if result is not None and resumed_from is not None:
            model = result[0]
            model.set_random_seed(self.seed)
            if self.eval_callback is not None:
                self.eval_callback.load_state_dict(resumed_from.progress["evaluation"])
        return result

    def _save_config(self, saved_hyperparams: dict[str, Any]) -> None:
        """RL Zoo's config files, written by a run's first sitting only (they describe the run)."""
        if self.sittings.resumed_from is None:
            super()._save_config(saved_hyperparams)

    def _checkpoint_progress(self, model: BaseAlgorithm) -> dict[str, Any]:
        """What a checkpoint keeps besides the model and buffer (``progress.json``)."""
        return self.sittings.progress(
            timesteps=model.num_timesteps // self.agents_per_team,
            evaluation=self.eval_callback.state_dict() if self.eval_callback is not None else None,
            monitor_bytes=self._train_monitor.written_bytes() if self._train_monitor is not None else None,
        )

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """RL Zoo's reading (file entry, trial parameters, ``-params`` overrides), then a check of every key
        and the entry's ``profile`` expanded (the saved config keeps the profile's name).

        rl_zoo3 prints the entry whatever the verbosity, with the file's ``n_timesteps`` even where ``-n``
        replaces it; :meth:`describe_hyperparameters` is printed instead, at ``--verbose`` 1 or more.
        """
        with contextlib.redirect_stdout(io.StringIO()):
            hyperparams, saved_hyperparams = super().read_hyperparameters()
        if self.algo in ZOO_ALGOS:
            check_hyperparams(self.algo, hyperparams, where=f"{self.config} [{self.env_name.gym_id}]")
            hyperparams = expand_profile(self.algo, hyperparams)
        if self.verbose > 0:
            print(self.describe_hyperparameters(saved_hyperparams))
        return hyperparams, saved_hyperparams

    def describe_hyperparameters(self, saved_hyperparams: dict[str, Any]) -> str:
        """The hyperparameters a run trains with, as printed before training: where they come from, and
        ``n_timesteps`` the budget trained (``-n`` where given, with a line saying what it replaces).

        :param saved_hyperparams: the entry as RL Zoo saves it in ``config.yml``
        """
        shown = dict(saved_hyperparams)
        entry = self.env_name.gym_id
        if self.config.endswith((".yml", ".yaml")) and entry not in load_hyperparams_file(self.config):
            entry = "default"
        origin = f"{self.config}, entry {entry}"
        if self.storage and self.study_name and self.trial_id:
            origin += f", trial {self.trial_id} of study {self.study_name}"
        if self.custom_hyperparams:
            origin += f", -params {' '.join(sorted(self.custom_hyperparams))}"
        notes = []
        if self.n_timesteps > 0:
            notes.append(f"n_timesteps {self.n_timesteps}: from -n, instead of the entry's {int(shown['n_timesteps'])}")
            shown["n_timesteps"] = self.n_timesteps
        if self.optimize_hyperparameters:
            notes.append("(each trial replaces the tuned ones with its own)")
        header = f"hyperparameters of {self.algo} on {self.env_name.gym_id} ({origin}):"
        return "\n".join([header, pprint.pformat(shown, sort_dicts=False), *notes])

    def _preprocess_hyperparams(
        self, hyperparams: dict[str, Any]
    ) -> tuple[dict[str, Any], Callable | None, list[BaseCallback], Callable | None]:
        """RL Zoo's preprocessing, with ``layout_kwargs`` taken out for :meth:`create_envs`, and the entry's
        ``env_kwargs`` also for the evaluation env unless ``--eval-env-kwargs`` are given (RL Zoo gives them
        to the training env only)."""
        self._check_run_setup(hyperparams)
        self.layout_kwargs = dict(hyperparams.pop("layout_kwargs", None) or {})
        processed = super()._preprocess_hyperparams(hyperparams)
        if self._eval_env_kwargs_args is None:
            self.eval_env_kwargs = self.env_kwargs
        return processed

    def _check_run_setup(self, hyperparams: dict[str, Any]) -> None:
        """Hand the run's setup (these hyperparameters, the env's options with their defaults) to the
        sittings, which refuse a checkpoint set up otherwise (``-n``, where given, replaces the entry's
        ``n_timesteps``, so that one is not part of it)."""
        resolved = dict(hyperparams)
        if self.n_timesteps > 0:
            resolved.pop("n_timesteps", None)
        env_options = resolved_options(self.env_name.gym_id, **self.env_kwargs)
        self.sittings.check_setup(run_setup(resolved, env_options))

    def load_trial(
        self, storage: str, study_name: str, trial_id: int | None = None, convert: bool = True
    ) -> dict[str, Any]:
        """A stored trial's hyperparameters, its ``policy_kwargs`` merged into the file's (as during tuning)."""
        params = super().load_trial(storage, study_name, trial_id, convert)
        if convert and "policy_kwargs" in params and self.algo in ZOO_ALGOS:
            entries = load_hyperparams_file(self.config)
            entry = entries.get(self.env_name.gym_id, entries.get("default", {}))
            file_kwargs = evaluate_kwargs_string(entry.get("policy_kwargs", {}))
            params["policy_kwargs"] = merge_policy_kwargs(file_kwargs, params["policy_kwargs"])
        return params

    # ---------------------------------------------------------------------------------- envs
    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        """Joint-layout VecEnv of ``n_envs`` worlds, monitored into the run folder unless ``eval_env``/``no_log``.

        :param n_envs: number of worlds
        :param eval_env: the env is used for evaluation (no monitor file, frozen normalisation)
        :param no_log: write no monitor file (hyperparameter optimisation)
        """
        if self.env_wrapper is not None:
            if self.shared_layout:
                raise ValueError(
                    f"{self.algo} trains on the shared layout, built from the env id: env_wrapper "
                    f"{self.env_wrapper} has no per-agent env to wrap; use vec_env_wrapper"
                )
            return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        log_dir = None if eval_env or no_log else self.save_path
        env_kwargs = self.eval_env_kwargs if eval_env else self.env_kwargs
        env = make_zoo_vec_env(
            self.algo,
            self.env_name.gym_id,
            n_envs=n_envs,
            seed=self.seed,
            env_kwargs=env_kwargs,
            layout_kwargs=self.layout_kwargs,
            vec_env_cls=self.vec_env_class,
            vec_env_kwargs=self.vec_env_kwargs,
        )
        if self.shared_layout and not eval_env:
            self.agents_per_team = env.n_agents
        info_keywords = tuple(self.monitor_kwargs.get("info_keywords", EPISODE_INFO_KEYS))
        # A resumed run's episodes go on in its monitor file, from where it stood at the checkpoint.
        resumed_from = self.sittings.resumed_from
        append = resumed_from is not None
        keep_bytes = resumed_from.progress.get("monitor_bytes") if resumed_from is not None else None
        monitor = EpisodeStatsVecMonitor(
            env,
            filename=log_dir,
            info_keywords=info_keywords,
            append=append,
            keep_bytes=keep_bytes,
        )
        if not eval_env:
            self._train_monitor = monitor
        env = monitor
        if self.vec_env_wrapper is not None:
            env = self.vec_env_wrapper(env)
        env = self._maybe_normalize(env, eval_env)
        if self.frame_stack is not None:
            env = VecFrameStack(env, self.frame_stack)
        return env

    # ----------------------------------------------------------------------------- callbacks
    def create_callbacks(self) -> None:
        """RL Zoo's progress bar and checkpoints, with :class:`FinalEvalCallback` as the evaluation."""
        eval_freq, self.eval_freq = self.eval_freq, -1
        super().create_callbacks()
        self.eval_freq = eval_freq
        if self.optimize_hyperparameters:
            return
        self._create_eval_callback()
        if self.sittings.checkpoint_every > 0:
            # After the evaluation, so that a checkpoint on an evaluation step keeps that evaluation.
            checkpoints = run_checkpoints(self.save_path)
            save_freq = max(self.sittings.checkpoint_every // self.n_envs, 1)
            self.callbacks.append(ResumeCheckpointCallback(save_freq, checkpoints, self._checkpoint_progress))

    def _create_eval_callback(self) -> None:
        """The :class:`FinalEvalCallback` (:class:`TeamEvalCallback` on the shared layout), if ``eval_freq > 0``."""
        if self.eval_freq <= 0:
            return
        # One call steps n_envs teams (joint layout: n_envs slots; shared layout: n_envs * N slots).
        self.eval_freq = max(self.eval_freq // self.n_envs, 1)
        eval_env = self.create_envs(self.n_eval_envs, eval_env=True)
        kwargs: dict[str, Any] = {
            "n_eval_episodes": self.n_eval_episodes,
            "eval_freq": self.eval_freq,
            "log_path": self.save_path,
            "best_model_save_path": self.save_path,
            "deterministic": self.deterministic_eval,
            "callback_on_new_best": SaveVecNormalizeCallback(save_freq=1, save_path=self.params_path),
            "verbose": self.verbose,
        }
        if self.shared_layout:
            self.eval_callback = TeamEvalCallback(eval_env, eval_env.unwrapped.n_agents, **kwargs)
        else:
            self.eval_callback = FinalEvalCallback(eval_env, **kwargs)
        self.callbacks.append(self.eval_callback)

    # ------------------------------------------------------------------------------ training
    def learn(self, model: BaseAlgorithm) -> None:
        """Train for ``n_timesteps`` team steps (``n_timesteps * agents_per_team`` SB3 steps), timed.

        As RL Zoo's ``learn`` (its log interval and callbacks; Ctrl-C ends training, and the model trained so
        far is evaluated and saved), except that a resumed run trains the steps left after its checkpoint,
        counting on from there (callbacks too, so that evaluations and checkpoints keep their steps), and
        that a run stopped by an error is not evaluated once more: RL Zoo ends its first callback in a
        ``finally``, which made a final evaluation of the model the error stopped.
        """
        self.sittings.start_training()
        for callback in self.callbacks:
            callback.n_calls = model.num_timesteps // model.n_envs
        kwargs: dict[str, Any] = {"callback": self.callbacks} if self.callbacks else {}
        if self.log_interval != -1:
            kwargs["log_interval"] = self.log_interval if self.log_interval > -1 else None
        steps_left = self.n_timesteps * self.agents_per_team - model.num_timesteps
        try:
            model.learn(steps_left, reset_num_timesteps=self.sittings.resumed_from is None, **kwargs)
        except KeyboardInterrupt:
            for callback in self.callbacks:  # SB3 did not end them: progress bar, final evaluation
                callback.on_training_end()
        finally:
            assert model.env is not None
            model.env.close()
        self.sittings.end_training()

    def hyperparameters_optimization(self) -> None:
        """RL Zoo's Optuna loop, with tuned policy options merged into the file's ``policy_kwargs``, on an
        RDB storage created first in a way that other tuning processes starting at once do not break."""
        from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER

        from sb3_graphmarl.zoo.registration import make_sampler
        from sb3_graphmarl.zoo.study import create_rdb_storage, is_rdb_url

        if is_rdb_url(self.storage):
            create_rdb_storage(self.storage)
        if self.algo in ZOO_ALGOS:
            HYPERPARAMS_SAMPLER[self.algo] = make_sampler(self.algo, self._hyperparams.get("policy_kwargs"))
        super().hyperparameters_optimization()

    def objective(self, trial: optuna.Trial) -> float:
        """RL Zoo's trial, in team steps and team episodes on the shared layout.

        rl_zoo3 learns ``n_timesteps`` SB3 steps, evaluates every ``n_timesteps / n_evaluations`` of them
        and counts ``n_eval_episodes`` slot episodes; all three are scaled by :attr:`agents_per_team`
        for the trial, so ``-n``, ``--n-evaluations`` and ``--eval-episodes`` mean what they mean in
        training (the pruner, made before, keeps the given ``n_evaluations``).
        """
        saved = self.n_timesteps, self.n_evaluations, self.n_eval_episodes
        n = self.agents_per_team
        self.n_timesteps, self.n_evaluations, self.n_eval_episodes = (value * n for value in saved)
        try:
            return super().objective(trial)
        finally:
            self.n_timesteps, self.n_evaluations, self.n_eval_episodes = saved

    def save_trained_model(self, model: BaseAlgorithm) -> None:
        """Save as RL Zoo does, draw this run's learning curve and print the summary. Once the run has
        trained all its steps (not after a Ctrl-C), its checkpoints are removed."""
        with self._rl_zoo_messages():
            super().save_trained_model(model)
        if model.num_timesteps >= self.n_timesteps * self.agents_per_team:
            run_checkpoints(self.save_path).remove()
        curve = self._plot_run()
        print(self.summary(model, curve))

    def _plot_run(self) -> str | None:
        """Learning curve of this run (``learning_curve.png`` in the run folder); None without evaluations."""
        from sb3_graphmarl.zoo.plot import load_runs, plot_learning_curves

        runs = load_runs([self.save_path])
        if not runs:
            return None
        path = f"{self.save_path}/learning_curve.png"
        plot_learning_curves(runs, path)
        return path

    def summary(self, model: BaseAlgorithm, curve_path: str | None = None) -> str:
        """Text summary of a finished run: last evaluation, time, and where its files are.

        :param model: the trained model
        :param curve_path: path of the learning-curve figure, if one was drawn
        """
        steps = f"{model.num_timesteps} env steps"
        if self.shared_layout:
            steps = f"{model.num_timesteps // self.agents_per_team} team steps ({model.num_timesteps} agent-steps)"
        lines = [
            f"==== {self.algo} on {self.env_name.gym_id} (seed {self.command_seed}): {steps} in "
            f"{self.sittings.training_seconds:.1f} s"
        ]
        if self.sittings.resumed_at:
            lines.append(f"resumed at team steps {self.sittings.resumed_at} (training seconds summed over the sittings)")
        callback = self.eval_callback
        if callback is not None and callback.evaluations_results:
            rewards = np.asarray(callback.evaluations_results[-1])
            lines.append(
                f"last evaluation ({len(rewards)} greedy episodes): return {rewards.mean():.2f} +/- {rewards.std():.2f}"
            )
            if callback.evaluations_successes:
                wins = np.asarray(callback.evaluations_successes[-1], dtype=float)
                lines.append(f"win/success rate: {wins.mean():.1%}")
        lines.append(f"model: {self.save_path}/{self.env_name}.zip")
        if callback is not None:
            lines.append(f"evaluations: {self.save_path}/evaluations.npz, best model: {self.save_path}/best_model.zip")
        if self.tensorboard_log is not None:
            lines.append(f"tensorboard: {self.tensorboard_log}")
        if curve_path is not None:
            lines.append(f"learning curve: {curve_path}")
        lines.append(
            f"replay: python -m sb3_graphmarl.zoo enjoy --algo {self.algo} --env {self.env_name.gym_id} -f {self.log_folder}"
        )
        return "\n".join(lines)
