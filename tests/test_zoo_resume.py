"""Runs longer than one sitting: ``train --checkpoint-every`` / ``--resume``, the checkpoint folder, and the
benchmark taking a cut-off run on from its checkpoint."""

from __future__ import annotations

import csv
import inspect
import io
import json

import numpy as np
import pytest
import torch as th
from graphmarl_envs.combat.batched import CombatBatch

from sb3_graphmarl import QMIX
from sb3_graphmarl.adapters import make_joint_vec_env
from sb3_graphmarl.common.checkpoints import CheckpointFolder
from sb3_graphmarl.vd.algorithm import ValueDecomposition
from sb3_graphmarl.zoo import benchmark
from sb3_graphmarl.zoo.benchmark import Suite, run_suite, suite_status
from sb3_graphmarl.zoo.sittings import run_identity, take_option
from sb3_graphmarl.zoo.train import train_command

ENV = "graphmarl/Combat-3m-v0"
RUN = ["--algo", "qmix", "--env", ENV, "--seed", "0", "-n", "600", "--eval-freq", "200", "--eval-episodes", "2",
       "--n-eval-envs", "2", "-params", "batch_size:2", "n_envs:1"]


class PowerCut(RuntimeError):
    pass


def cut_power_after(monkeypatch: pytest.MonkeyPatch, step: int) -> None:
    """Make QMIX's updates raise once ``step`` env steps are done, as a crash would stop the process."""
    train = ValueDecomposition.train

    def train_until_the_cut(self, *args, **kwargs):
        if self.num_timesteps > step:
            raise PowerCut(f"at step {self.num_timesteps}")
        return train(self, *args, **kwargs)

    monkeypatch.setattr(ValueDecomposition, "train", train_until_the_cut)


def train_until_cut(monkeypatch: pytest.MonkeyPatch, command: list[str], step: int) -> None:
    """``train_command(command)``, cut off (:class:`PowerCut`) once ``step`` env steps are done."""
    with monkeypatch.context() as patch:
        cut_power_after(patch, step)
        with pytest.raises(PowerCut):
            train_command(command)


def monitor_rows(run) -> list[dict]:
    with open(run / "monitor.csv") as handle:
        assert handle.readline().startswith("#")  # one header line
        return list(csv.DictReader(handle))


# ------------------------------------------------------------------------------------ checkpoint folder
def test_a_checkpoint_keeps_model_buffer_and_record_and_only_the_newest_is_kept(tmp_path):
    model = QMIX("GraphPolicy", make_joint_vec_env(ENV, n_envs=1, seed=0), batch_size=2, seed=0)
    model.learn(200)
    checkpoints = CheckpointFolder(tmp_path / "resume")
    assert checkpoints.latest() is None
    checkpoints.save(model, {"note": "first"})
    model.learn(120, reset_num_timesteps=False)
    checkpoint = checkpoints.save(model, {"note": "second"})
    assert sorted(path.name for path in checkpoints.path.iterdir()) == ["progress.json", f"step_{model.num_timesteps}"]
    assert checkpoints.latest() == checkpoint and checkpoint.progress == {"note": "second", "checkpoint": "step_320"}
    loaded = checkpoint.load(QMIX, env=make_joint_vec_env(ENV, n_envs=1, seed=0))
    assert loaded.num_timesteps == 320
    assert loaded.replay_buffer.size() == model.replay_buffer.size() > 0  # finished episodes only
    for name, value in model.policy.state_dict().items():
        th.testing.assert_close(loaded.policy.state_dict()[name], value, rtol=0, atol=0)
    checkpoints.remove()
    assert not checkpoints.path.exists() and checkpoints.latest() is None


def test_a_progress_file_naming_a_missing_step_is_an_error(tmp_path):
    (tmp_path / "progress.json").write_text(json.dumps({"checkpoint": "step_5"}))
    with pytest.raises(FileNotFoundError, match="step_5"):
        CheckpointFolder(tmp_path).latest()


# --------------------------------------------------------------------------------------- train flags
def test_sitting_flags_are_not_part_of_a_runs_identity():
    assert run_identity(["--algo", "qmix", "--checkpoint-every", "50", "--resume", "-n", "9"]) == "--algo qmix -n 9"
    assert run_identity(["--checkpoint-every=50", "--algo", "qmix"]) == "--algo qmix"
    assert take_option(["-n", "9", "--resume"], "--resume", takes_value=False) == ("", ["-n", "9"])
    assert take_option(["-n", "9"], "--resume", takes_value=False) == (None, ["-n", "9"])
    with pytest.raises(ValueError, match="--checkpoint-every needs a value"):
        take_option(["--checkpoint-every"], "--checkpoint-every")
    with pytest.raises(ValueError, match="positive number of team steps"):
        train_command([*RUN, "--checkpoint-every", "0"])


def test_a_cut_off_run_goes_on_from_its_checkpoint_in_its_own_folder(tmp_path, monkeypatch, capsys):
    logs = tmp_path / "logs"
    command = [*RUN, "-f", str(logs), "--checkpoint-every", "200"]
    train_until_cut(monkeypatch, command, 450)
    run = logs / "qmix" / "graphmarl-Combat-3m-v0_1"
    progress = json.loads((run / "resume" / "progress.json").read_text())
    assert progress["timesteps"] == 400 and progress["checkpoint"] == "step_400" and progress["resumed_at"] == []
    assert progress["run_identity"] == run_identity(command)
    assert progress["evaluation"]["timesteps"] == [200, 400]
    assert not (run / "graphmarl-Combat-3m-v0.zip").exists()
    # The model the crash stopped is not evaluated once more (RL Zoo would, in a finally).
    assert np.load(run / "evaluations.npz")["timesteps"].tolist() == [200, 400]
    rows_before = monitor_rows(run)
    with open(run / "monitor.csv", "rb") as handle:  # bytes: csv ends its rows with \r\n
        at_checkpoint = handle.read(progress["monitor_bytes"]).decode()
    rows_at_checkpoint = list(csv.DictReader(io.StringIO(at_checkpoint.split("\n", 1)[1])))
    cut_off_rows = rows_before[len(rows_at_checkpoint) :]
    assert cut_off_rows and rows_before[: len(rows_at_checkpoint)] == rows_at_checkpoint
    config_before = (run / "graphmarl-Combat-3m-v0" / "args.yml").read_text()

    capsys.readouterr()
    train_command([*command, "--resume"])
    out = capsys.readouterr().out
    assert "goes on from team step 400" in out and "resumed at team steps [400]" in out
    assert sorted(path.name for path in (logs / "qmix").iterdir()) == ["graphmarl-Combat-3m-v0_1"]  # no new run
    assert not (run / "resume").exists()  # finished: its checkpoints are gone
    evaluations = np.load(run / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [200, 400, 600]
    np.testing.assert_allclose(evaluations["results"][:2], progress["evaluation"]["results"])
    model = QMIX.load(run / "graphmarl-Combat-3m-v0.zip")
    assert model.num_timesteps == 600
    # Appended to under the one header, from where the file stood at the checkpoint: the episodes the
    # cut-off sitting finished after it are gone (the resumed sitting's own follow).
    rows = monitor_rows(run)
    assert rows[: len(rows_at_checkpoint)] == rows_at_checkpoint and len(rows) > len(rows_at_checkpoint)
    assert rows[len(rows_at_checkpoint) : len(rows_before)] != cut_off_rows
    assert (run / "graphmarl-Combat-3m-v0" / "args.yml").read_text() == config_before  # the run's own config


def test_ctrl_c_saves_and_evaluates_the_model_so_far_and_keeps_the_checkpoint(tmp_path, monkeypatch):
    logs = tmp_path / "logs"
    train = ValueDecomposition.train

    def interrupted(self, *args, **kwargs):
        if self.num_timesteps > 250:
            raise KeyboardInterrupt
        return train(self, *args, **kwargs)

    monkeypatch.setattr(ValueDecomposition, "train", interrupted)
    train_command([*RUN, "-f", str(logs), "--checkpoint-every", "200"])  # returns, as RL Zoo's train does
    run = logs / "qmix" / "graphmarl-Combat-3m-v0_1"
    model = QMIX.load(run / "graphmarl-Combat-3m-v0.zip")
    assert 250 < model.num_timesteps < 600
    assert np.load(run / "evaluations.npz")["timesteps"].tolist() == [200, model.num_timesteps]
    assert json.loads((run / "resume" / "progress.json").read_text())["timesteps"] == 200  # not finished


def test_a_resumed_sitting_is_reproducible(tmp_path, monkeypatch):
    results = []
    for attempt in ("a", "b"):
        logs = tmp_path / attempt
        command = [*RUN, "-f", str(logs), "--checkpoint-every", "200"]
        train_until_cut(monkeypatch, command, 250)
        train_command([*command, "--resume"])
        results.append(np.load(logs / "qmix" / "graphmarl-Combat-3m-v0_1" / "evaluations.npz")["results"])
    np.testing.assert_array_equal(*results)


def test_a_run_can_be_cut_off_again_and_keeps_its_checkpoint_interval(tmp_path, monkeypatch, capsys):
    logs = tmp_path / "logs"
    command = [*RUN, "-f", str(logs)]
    for cut, flags in ((250, ["--checkpoint-every", "200"]), (450, ["--resume"])):  # no interval given
        train_until_cut(monkeypatch, [*command, *flags], cut)
    progress = json.loads((logs / "qmix" / "graphmarl-Combat-3m-v0_1" / "resume" / "progress.json").read_text())
    assert progress["timesteps"] == 400 and progress["resumed_at"] == [200] and progress["checkpoint_every"] == 200
    capsys.readouterr()
    train_command([*command, "--resume"])
    assert "resumed at team steps [200, 400]" in capsys.readouterr().out


def test_resume_refuses_a_checkpoint_of_another_command_and_starts_anew_without_one(tmp_path, monkeypatch, capsys):
    logs = tmp_path / "logs"
    command = [*RUN, "-f", str(logs), "--checkpoint-every", "200"]
    train_until_cut(monkeypatch, command, 250)
    with pytest.raises(ValueError, match="made by another command"):
        train_command([*command[:-2], "--checkpoint-every", "200", "--resume", "-params", "batch_size:4"])
    other = tmp_path / "other"
    train_command([*RUN, "-f", str(other), "-n", "100", "--resume"])
    assert "a new run starts" in capsys.readouterr().out
    assert (other / "qmix" / "graphmarl-Combat-3m-v0_1" / "graphmarl-Combat-3m-v0.zip").is_file()


def test_a_shared_layout_run_resumes_in_team_steps(tmp_path, monkeypatch):
    """HGAT-PPO (one slot per agent): checkpoints, counters and the team evaluation record are in team steps."""
    from stable_baselines3 import PPO

    logs = tmp_path / "logs"
    command = [
        "--algo", "ppo_hgat", "--env", "graphmarl/CooperativeNavigation-v0", "--seed", "0", "-n", "600",
        "--eval-freq", "200", "--eval-episodes", "3", "--n-eval-envs", "2", "-f", str(logs),
        "-params", "n_envs:2", "n_steps:25", "batch_size:50", "n_epochs:2", "--checkpoint-every", "200",
    ]
    train = PPO.train

    def train_until_the_cut(self):
        if self.num_timesteps > 3 * 450:  # agent-steps of 3 agents
            raise PowerCut(f"at agent-step {self.num_timesteps}")
        return train(self)

    with monkeypatch.context() as patch:
        patch.setattr(PPO, "train", train_until_the_cut)
        with pytest.raises(PowerCut):
            train_command(command)
    run = logs / "ppo_hgat" / "graphmarl-CooperativeNavigation-v0_1"
    progress = json.loads((run / "resume" / "progress.json").read_text())
    assert progress["timesteps"] == 400 and progress["evaluation"]["timesteps"] == [200, 400]
    train_command([*command, "--resume"])
    evaluations = np.load(run / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [200, 400, 600]
    assert evaluations["results"].shape == (3, 3)  # 3 team episodes per evaluation
    assert not (run / "resume").exists()


# ---------------------------------------------------------------------------------------- benchmark
def test_the_benchmark_takes_a_cut_off_run_on_from_its_checkpoint(tmp_path, monkeypatch):
    """``--resume`` with ``--checkpoint-every``: the run cut off after its checkpoint is trained on with
    ``train --resume``, its row sums the sittings and says where it resumed, and its command is the one of
    an uninterrupted run."""
    suite = Suite(("qmix",), (ENV,), (0,), 600, checkpoint_every=200)
    train_args = [
        "--eval-freq", "200", "--eval-episodes", "2", "--n-eval-envs", "2", "-params", "batch_size:2", "n_envs:1"
    ]
    launched = []

    def run_in_this_process(command, log_path=None):
        launched.append(command)
        with monkeypatch.context() as patch:
            if "--resume" not in command:
                cut_power_after(patch, 450)
            try:
                train_command(command[4:])  # after "python -m sb3_graphmarl.zoo train"
            except PowerCut:
                return benchmark.subprocess.CompletedProcess(command, 1, "", "power cut")
        return benchmark.subprocess.CompletedProcess(command, 0, "", "")

    monkeypatch.setattr(benchmark, "run_training", run_in_this_process)
    logs = str(tmp_path / "logs")
    (cut_row,) = run_suite(suite, logs, extra_args=train_args)  # the suite's checkpoint interval
    assert cut_row["status"] == "failed (1)"
    assert [(row["state"], row["checkpoint"]) for row in suite_status(suite, logs, train_args)] == [("failed (1)", 400)]
    assert suite_status(suite, str(tmp_path / "elsewhere"), train_args)[0]["state"] == "not started"
    (row,) = run_suite(suite, logs, extra_args=train_args, resume=True)
    assert launched[0][-2:] == ["--checkpoint-every", "200"] and launched[1][-3:] == ["--checkpoint-every", "200", "--resume"]
    assert row["status"] == "ok" and row["timesteps"] == 600 and row["resumed_at"] == "400"
    assert row["command"] == cut_row["command"] and "--checkpoint-every" not in row["command"]
    assert row["run_folder"] == cut_row["run_folder"]
    (status,) = suite_status(suite, logs, train_args)
    assert status["state"] == "finished" and status["mean_return"] == row["mean_return"] and status["checkpoint"] == ""


def test_resume_refuses_a_checkpoint_whose_command_now_resolves_to_another_setup(tmp_path, monkeypatch):
    """The same command after an env default or a hyperparameter file changed would train another run under
    the first one's record: refused, each difference named; unchanged, it resumes."""
    config = tmp_path / "qmix.yml"
    entry = f"{ENV}:\n  policy: GraphPolicy\n  n_timesteps: 600\n  batch_size: 2\n  n_envs: 1\n"
    config.write_text(entry)
    command = [*RUN[:-3], "-conf", str(config), "-f", str(tmp_path / "logs"), "--checkpoint-every", "200"]
    train_until_cut(monkeypatch, command, 250)
    progress = json.loads((tmp_path / "logs" / "qmix" / "graphmarl-Combat-3m-v0_1" / "resume" / "progress.json").read_text())
    assert progress["setup"]["env"]["spawn_shuffle"] == "False" and progress["setup"]["hyperparams"]["batch_size"] == "2"

    with monkeypatch.context() as patch:  # a new default of the env
        init = CombatBatch.__init__
        names = list(inspect.signature(init).parameters)[-len(init.__defaults__) :]
        defaults = [True if name == "spawn_shuffle" else value for name, value in zip(names, init.__defaults__)]
        patch.setattr(init, "__defaults__", tuple(defaults))
        with pytest.raises(ValueError, match=r"set up otherwise[\s\S]*env spawn_shuffle: False -> True"):
            train_command([*command, "--resume"])
    config.write_text(entry + "  gamma: 0.9\n")  # a new value in the file
    with pytest.raises(ValueError, match=r"\n  hyperparams gamma: \(not set\) -> 0.9\n"):
        train_command([*command, "--resume"])
    config.write_text(entry)
    train_command([*command, "--resume"])
    assert np.load(tmp_path / "logs" / "qmix" / "graphmarl-Combat-3m-v0_1" / "evaluations.npz")["timesteps"][-1] == 600
