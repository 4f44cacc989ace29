"""``zoo benchmark`` as an Optuna grid study: workers sharing one storage, the study's status, killed and
failed cells retried, runs recorded before the study, and bad input."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from sb3_graphmarl.zoo import benchmark
from sb3_graphmarl.zoo.benchmark import SUITES, Suite, run_suite, suite_status

ENV = "graphmarl/Combat-3m-v0"
REPO = Path(__file__).resolve().parents[1]
RECORDED_CALIBRATION = REPO / "benchmarks" / "results" / "smac_calibration" / "runs_shuffled"
#: A few hundred steps, updates from the second episode on, one evaluation at the end.
TINY_TRAIN = "--eval-episodes 2 --n-eval-envs 2 -params batch_size:2 n_envs:1"


def grid_study(log_folder: Path, suite: Suite, train_args=()) -> optuna.Study:
    cells = benchmark.grid_cells(suite, str(log_folder), train_args)
    url = benchmark.default_storage(str(log_folder))
    return optuna.load_study(study_name=benchmark.study_name(suite, cells), storage=url)


def fake_run(status: str = "ok", seconds: float = 0.0, calls: list | None = None):
    """A stand-in for one cell's training, returning a row with ``status`` after ``seconds``."""

    def run(algo, env, seed, command, log_folder, resume=False, setting=""):
        if calls is not None:
            calls.append((algo, seed, resume))
        time.sleep(seconds)
        return dict(algo=algo, env=env, seed=seed, status=status, win_rate=0.5 if status == "ok" else "",
                    mean_return=1.0, seconds=seconds, run_folder="", command=benchmark._display_command(command))

    return run


def test_two_workers_on_one_sqlite_file_share_a_grid_without_running_a_cell_twice(tmp_path):
    """Two ``zoo benchmark`` processes started together on the smoke suite (QMIX and G2ACG on 3m, a few
    hundred steps): each cell is trained once, each worker trains one, and the study holds both rows."""
    logs = tmp_path / "logs"
    command = [
        sys.executable, "-m", "sb3_graphmarl.zoo", "benchmark", "--suite", "smoke", "-n", "200",
        "--train-args", f"{TINY_TRAIN} --num-threads 1", "-f", str(logs),
    ]
    workers = [
        subprocess.Popen([*command, "-o", str(tmp_path / f"table_{k}")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, cwd=tmp_path)
        for k in range(2)
    ]
    outputs = [worker.communicate(timeout=600) for worker in workers]
    assert [worker.returncode for worker in workers] == [0, 0], [err[-3000:] for _, err in outputs]
    trained = [[line for line in out.splitlines() if ": ok, win rate" in line] for out, _ in outputs]
    assert [len(lines) for lines in trained] == [1, 1] and trained[0] != trained[1], trained
    for algo in ("qmix", "g2acg"):
        runs = sorted(path.name for path in (logs / "seed_0" / algo).glob(f"{ENV.replace('/', '-')}_*"))
        assert runs == [f"{ENV.replace('/', '-')}_1"], (algo, runs)
        train_log = (logs / "seed_0" / algo / f"{ENV.replace('/', '-')}.train.log").read_text()
        assert sum(line.startswith("# ") for line in train_log.splitlines()) == 1  # one training of the cell
    # The worker that ended last found both cells' rows in the study.
    assert max((tmp_path / f"table_{k}.md").read_text().count("| ok |") for k in range(2)) == 2
    (name,) = optuna.study.get_all_study_names(benchmark.default_storage(str(logs)))
    study = optuna.load_study(study_name=name, storage=benchmark.default_storage(str(logs)))
    complete = [trial for trial in study.trials if trial.state == TrialState.COMPLETE]
    assert sorted(trial.params["cell"] for trial in complete) == [0, 1]
    assert all(trial.state == TrialState.PRUNED for trial in study.trials if trial not in complete)
    assert {trial.user_attrs["row"]["timesteps"] for trial in complete} == {200}


@pytest.mark.filterwarnings("ignore:Heartbeat of storage is supposed to be used with Study.optimize")
def test_a_cell_handed_to_two_trials_is_run_by_the_first(tmp_path, monkeypatch):
    """A cell held by two trials at once (two workers starting together queue a failed cell each, or a trial
    is asked for while the last cells run): the trial of lower number runs it, the other is pruned."""
    calls = []
    monkeypatch.setattr(benchmark, "_run_one", fake_run(calls=calls))
    suite = Suite(("qmix", "g2acg"), (ENV,), (0,), 100, name="dup")
    cells = benchmark.grid_cells(suite, str(tmp_path))
    study = benchmark.open_grid_study(benchmark.open_storage(benchmark.default_storage(str(tmp_path))), "dup", cells)
    study.enqueue_trial({"cell": 1})
    study.enqueue_trial({"cell": 1})
    first, second = study.ask(), study.ask()
    by_key = {cell.key: cell for cell in cells}
    with pytest.raises(optuna.TrialPruned, match="trial 0 holds this cell"):
        benchmark.run_cell_trial(second, study, by_key, str(tmp_path), False, None)
    assert benchmark.run_cell_trial(first, study, by_key, str(tmp_path), False, None) == 0.5
    assert calls == [("g2acg", 0, False)]
    assert second.user_attrs["duplicate_of"] == 0


def test_status_reads_the_study_and_a_failed_cell_is_queued_again(tmp_path, monkeypatch):
    suite = Suite(("qmix", "g2acg"), (ENV,), (0,), 100, name="status")
    logs = str(tmp_path / "logs")
    assert [row["state"] for row in suite_status(suite, logs)] == ["not started", "not started"]
    assert not (tmp_path / "logs").exists()  # --status creates no storage
    failing = fake_run(status="failed (1)")
    succeeding = fake_run()
    monkeypatch.setattr(
        benchmark, "_run_one", lambda algo, *args, **kwargs: (failing if algo == "g2acg" else succeeding)(algo, *args, **kwargs)
    )
    rows = run_suite(suite, logs)
    assert [(row["algo"], row["status"]) for row in rows] == [("qmix", "ok"), ("g2acg", "failed (1)")]
    status = suite_status(suite, logs)
    assert [(row["algo"], row["state"], row["win_rate"]) for row in status] == [
        ("qmix", "finished", 0.5), ("g2acg", "failed (1)", "")
    ]
    calls = []
    monkeypatch.setattr(benchmark, "_run_one", fake_run(calls=calls))
    rows = run_suite(suite, logs, resume=True)
    assert calls == [("g2acg", 0, True)]  # the finished cell is not run again
    assert [row["status"] for row in rows] == ["ok", "ok"]
    assert [row["state"] for row in suite_status(suite, logs)] == ["finished", "finished"]
    # Another grid (another budget) is another study: nothing of it has started.
    assert {row["state"] for row in suite_status(benchmark.replace(suite, n_timesteps=200), logs)} == {"not started"}


KILLED_WORKER = """
import sys
from sb3_graphmarl.zoo import benchmark

def training_until_killed(algo, env, seed, command, log_folder, resume=False, setting=""):
    benchmark.run_training(["sleep", "60"])
    return dict(algo=algo, env=env, seed=seed, status="ok", win_rate=0.0)

benchmark._run_one = training_until_killed
suite = benchmark.Suite(("qmix",), ("graphmarl/Combat-3m-v0",), (0,), 100, name="killed")
benchmark.run_suite(suite, sys.argv[1], heartbeat_interval=1, grace_period=2)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the training's end with its worker needs prctl")
def test_a_queued_cell_goes_to_one_of_two_workers_that_ask_at_once(tmp_path):
    """A resumed grid queues its stopped cells; two workers asking for one at the same moment must not both
    be handed the same trial (on SQLite they were, about one time in four: both trained the cell in one
    run folder). Thirty rounds: such a race passes them all with a chance of about 2e-4."""
    import threading

    url = benchmark.default_storage(str(tmp_path))
    studies = [
        optuna.create_study(study_name="grid", storage=benchmark.open_storage(url), load_if_exists=True)
        for _ in range(2)
    ]
    for round_ in range(30):
        studies[0].enqueue_trial({"cell": round_})
        barrier, handed = threading.Barrier(2), [None, None]

        def ask(k: int) -> None:
            barrier.wait()
            handed[k] = studies[k].ask().number

        threads = [threading.Thread(target=ask, args=(k,)) for k in range(2)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        assert handed[0] != handed[1], f"round {round_}: both workers were handed trial {handed[0]}"
        for number in handed:
            studies[0].tell(number, 0.0)


def test_a_killed_workers_cell_is_retried_by_the_next_worker(tmp_path, monkeypatch):
    """A worker killed without a word (SIGKILL) takes its training with it, and once its heartbeat is older
    than the grace period the next worker fails its trial and runs the cell again."""
    worker = subprocess.Popen([sys.executable, "-c", KILLED_WORKER, str(tmp_path)], cwd=tmp_path)
    suite = Suite(("qmix",), (ENV,), (0,), 100, name="killed")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # until the worker's cell trains
        training = subprocess.run(["pgrep", "-P", str(worker.pid), "sleep"], capture_output=True, text=True)
        if training.stdout.split():
            break
        time.sleep(0.2)
    (training_pid,) = map(int, training.stdout.split())
    assert [row["state"].split(" (")[0] for row in suite_status(suite, str(tmp_path))] == ["running"]
    worker.send_signal(signal.SIGKILL)
    worker.wait()
    for _ in range(100):  # the training was sent SIGTERM when its worker died
        state = subprocess.run(["ps", "-o", "stat=", "-p", str(training_pid)], capture_output=True, text=True).stdout
        if state.strip() in ("", "Z"):  # ended (reaped, or a zombie of a container's init)
            break
        time.sleep(0.05)
    else:
        raise AssertionError("the killed worker's training goes on")
    time.sleep(2.5)  # past the grace period
    calls = []
    monkeypatch.setattr(benchmark, "_run_one", fake_run(calls=calls))
    (row,) = run_suite(suite, str(tmp_path), heartbeat_interval=1, grace_period=2, resume=True)
    assert row["status"] == "ok" and calls == [("qmix", 0, True)]
    killed, retry = grid_study(tmp_path, suite).trials
    assert killed.state == TrialState.FAIL
    assert retry.state == TrialState.COMPLETE and retry.system_attrs["failed_trial"] == killed.number
    assert retry.params == killed.params


STOPPED_SUITE = """
import sys, time
from sb3_graphmarl.zoo import benchmark

def slow_run(algo, env, seed, command, log_folder, resume=False, setting=""):
    print("started", seed, flush=True)
    time.sleep(3)
    return dict(algo=algo, env=env, seed=seed, status="ok", win_rate=None, seconds=3)

benchmark._run_one = slow_run
benchmark.run_suite(benchmark.Suite(("qmix",), ("graphmarl/Combat-3m-v0",), (0, 1, 2), 100), sys.argv[1], jobs=1)
"""


@pytest.mark.skipif(sys.platform == "win32", reason="SIGTERM is POSIX")
def test_a_terminated_benchmark_starts_none_of_its_queued_runs_and_its_cell_is_queued_again(tmp_path, monkeypatch):
    runner = subprocess.Popen([sys.executable, "-c", STOPPED_SUITE, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    assert runner.stdout.readline().startswith("started ")
    runner.send_signal(signal.SIGTERM)
    assert runner.wait(timeout=30) == 128 + signal.SIGTERM
    assert runner.stdout.read() == ""  # no other seed started
    suite = Suite(("qmix",), (ENV,), (0, 1, 2), 100)
    states = sorted(row["state"] for row in suite_status(suite, str(tmp_path)))
    assert states == ["not started", "not started", "stopped"]
    calls = []
    monkeypatch.setattr(benchmark, "_run_one", fake_run(calls=calls))
    assert len(run_suite(suite, str(tmp_path))) == 3 and len(calls) == 3


def test_runs_recorded_before_the_study_are_taken_and_cut_off_runs_resumed(tmp_path, monkeypatch):
    """The calibration as it was left: 2s3z seed 0 finished and recorded (``--record``), 8m cut off after a
    checkpoint. A grid started with the same command takes the first from its row and resumes the second;
    the suite as it is now pins the starting formation, so it takes neither (another env, another command)."""
    logs = tmp_path / "logs" / "smac_calibration"
    shutil.copytree(RECORDED_CALIBRATION, logs)
    recorded = json.loads(next(logs.rglob("benchmark_row.json")).read_text())
    monkeypatch.chdir(tmp_path)
    now = benchmark.replace(SUITES["smac_calibration"], envs=benchmark._combat("2s3z", "8m"), seeds=(0,))
    train_args = ["--num-threads", "1"]  # what --jobs 2 sets on two cores
    with pytest.warns(UserWarning, match="finished with another command") as caught:
        assert suite_status(now, "logs/smac_calibration", train_args)[0]["state"] == "not started"
    assert not any("only the torch threads differ" in str(w.message) for w in caught)  # the env differs
    suite = benchmark.replace(now, train_args=("--eval-freq", "20000"))  # the suite the records ran
    with pytest.warns(UserWarning, match="only the torch threads differ"):  # say, --jobs 1 on two cores
        assert suite_status(suite, "logs/smac_calibration", ["--num-threads", "2"])[0]["state"] == "not started"
    cells = benchmark.grid_cells(suite, "logs/smac_calibration", train_args)
    cut = logs / "seed_0" / "qmix" / "graphmarl-Combat-8m-v0_1" / "resume"
    (cut / "step_100000").mkdir(parents=True)
    (cut / "step_100000" / "model.zip").write_bytes(b"")
    identity = benchmark.run_identity(list(cells[1].command[1 + len(benchmark.TRAIN) :]))
    (cut / "progress.json").write_text(json.dumps(dict(
        checkpoint="step_100000", run_identity=identity, timesteps=100000, wall_seconds=3600.0, resumed_at=[],
    )))
    status = suite_status(suite, "logs/smac_calibration", train_args)
    assert [(row["env"], row["state"], row["checkpoint"]) for row in status] == [
        ("graphmarl/Combat-2s3z-v0", "finished before", ""), ("graphmarl/Combat-8m-v0", "not started", 100000),
    ]
    launched = []

    def training(command, log_path=None):
        launched.append(command)
        return subprocess.CompletedProcess(command, 0, "", "")

    monkeypatch.setattr(benchmark, "run_training", training)
    rows = run_suite(suite, "logs/smac_calibration", jobs=2, extra_args=train_args, resume=True)
    assert rows[0] == recorded  # read, not trained
    (command,) = launched
    assert command[-3:] == ["--checkpoint-every", "100000", "--resume"] and "graphmarl/Combat-8m-v0" in command
    assert rows[1]["seconds"] >= 3600.0 and rows[1]["resumed_at"] == "100000"
    assert suite_status(suite, "logs/smac_calibration", train_args)[0]["state"] == "finished"


def test_bad_input_is_refused_by_name(tmp_path, capsys):
    with pytest.raises(SystemExit):
        benchmark.benchmark_command(["--suite", "smok"])
    assert "invalid choice: 'smok'" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"unknown algorithm\(s\) \['qmx'\]"):
        benchmark.benchmark_command(["--algos", "qmx", "-f", str(tmp_path)])
    with pytest.raises(ValueError, match=r"unknown env id\(s\) \['graphmarl/Combat-3n-v0'\]"):
        benchmark.benchmark_command(["--envs", "graphmarl/Combat-3n-v0", "-f", str(tmp_path)])
    suite = SUITES["smoke"]
    with pytest.raises(ValueError, match="needs an SQLAlchemy URL"):
        run_suite(suite, str(tmp_path), storage=str(tmp_path / "study.log"))
    (tmp_path / "a_file").write_text("")
    with pytest.raises(ValueError, match="cannot open the benchmark storage 'sqlite:///.*a_file/grid.db'"):
        run_suite(suite, str(tmp_path), storage=f"sqlite:///{tmp_path / 'a_file' / 'grid.db'}")
    with pytest.raises(ValueError, match="cannot open the benchmark storage 'nosuchdb://"):
        run_suite(suite, str(tmp_path), storage="nosuchdb://host/grid")
    benchmark.open_grid_study(benchmark.open_storage(benchmark.default_storage(str(tmp_path))), "one",
                              benchmark.grid_cells(suite, str(tmp_path)))
    other_grid = benchmark.replace(suite, n_timesteps=100)
    with pytest.raises(ValueError, match="the study 'one' holds another grid"):
        benchmark.open_grid_study(benchmark.open_storage(benchmark.default_storage(str(tmp_path))), "one",
                                  benchmark.grid_cells(other_grid, str(tmp_path)))
    with pytest.raises(ValueError, match="the study 'one' holds another grid"):
        suite_status(other_grid, str(tmp_path), name="one")
    with pytest.raises(ValueError, match="grace period"):
        benchmark.open_storage(benchmark.default_storage(str(tmp_path)), heartbeat_interval=10, grace_period=5)


# ----------------------------------------------------------------------------- the MPE suites' records
@pytest.mark.parametrize("algo", benchmark.MPE_ALGOS)
def test_the_mpe_suites_hyperparameter_files_cover_the_tasks_and_every_key_is_real(algo, monkeypatch):
    from sb3_graphmarl.zoo.config import check_hyperparams, load_hyperparams_file

    monkeypatch.chdir(REPO)
    path = benchmark.hyperparams_variant(algo, SUITES["mpe_tasks"].hyperparams)
    assert path == f"zoo/{algo}_mpe_cpu.yml"  # as the rows show it, from a checkout
    entries = load_hyperparams_file(path)
    assert sorted(entries) == sorted(SUITES["mpe_tasks"].envs)
    for env_id, params in entries.items():
        check_hyperparams(algo, params, where=f"{path} [{env_id}]")
    (cell,) = [
        c for c in benchmark.grid_cells(SUITES["mpe_scale"], "logs") if (c.algo, c.setting, c.seed) == (algo, "N10", 0)
    ]
    assert cell.command[cell.command.index("--conf-file") + 1] == path
    assert "N:10" in cell.command and os.path.join("logs", "N10", "seed_0") in cell.command
    if algo.startswith("ppo"):
        assert cell.command[cell.command.index("-params") + 1] == "batch_size:1500"  # 50 steps x 12 worlds x 10 / 4


def _benchmark_script(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _report_module():
    return _benchmark_script("mpe_report")


def test_the_mpe_tables_are_rebuilt_from_their_records(tmp_path):
    report = _report_module()
    record = REPO / "benchmarks" / "results" / "mahgac" / "tasks_cpu_100k"
    rows = report.collect([str(record.with_suffix(".json"))])
    assert report.markdown(rows, report.column_labels(rows)) == record.with_suffix(".md").read_text()


def test_a_zoo_run_of_an_mpe_suite_is_read_as_a_table_row(tmp_path):
    """A recorded run of ``mpe_scale`` (its row, config and final evaluation) becomes a row of the tables."""
    import numpy as np
    import yaml

    run = tmp_path / "N5" / "seed_1" / "ppo_hgat" / "graphmarl-CooperativeNavigation-v0_1"
    (run / "graphmarl-CooperativeNavigation-v0").mkdir(parents=True)
    (run / "graphmarl-CooperativeNavigation-v0" / "args.yml").write_text(yaml.dump(
        {"env_kwargs": {"N": 5, "n_max": 5}, "conf_file": "zoo/ppo_hgat_mpe_cpu.yml", "device": "cpu"}
    ))
    (run / "graphmarl-CooperativeNavigation-v0" / "config.yml").write_text(yaml.dump({"policy": "HGATPolicy"}))
    successes = np.array([[0, 0, 0, 0], [1, 0, 1, 0]])
    np.savez(
        run / "evaluations.npz", timesteps=np.array([500, 1000]), successes=successes,
        ep_lengths=np.array([[50, 50, 50, 50], [20, 50, 30, 50]]), results=np.array([[-9.0] * 4, [-1.0, -3.0, -2.0, -2.0]]),
    )
    (run / benchmark.ROW_FILE).write_text(json.dumps(dict(
        algo="ppo_hgat", env="graphmarl/CooperativeNavigation-v0", seed=1, settings="N5", status="ok", timesteps=1000,
        seconds=12.5, resumed_at="",
    )))
    report = _report_module()
    (row,) = report.collect([str(tmp_path)])
    assert row == dict(
        algo="hgat_ppo", task="cooperative_navigation", N=5, seed=1, timesteps=1000, train_seconds=12.5, device="cpu",
        profile="mpe_cpu", success_rate=0.5, mean_episode_length=37.5, mean_successful_episode_length=25.0,
        mean_team_return=-2.0, eval_episodes=4,
    )
    assert "| cooperative_navigation | 5 | 50.0 ± 0.0 |" in report.markdown([row], ["hgat_ppo"])


def test_the_calibration_clock_adds_the_sittings_of_a_resumed_run(tmp_path):
    report = _benchmark_script("calibration_report")

    def table(seconds: float, steps: int) -> str:
        return f"|    time_elapsed     | {seconds:g} |\n|    total_timesteps  | {steps} |\n"

    # Sitting 1 reaches 300 steps at 30 s; sitting 2 resumes from the checkpoint at 200 (reached at 20 s)
    # and runs 400 more steps at 4 steps per second.
    log = tmp_path / "run.train.log"
    tables = [table(10, 100), table(20, 200), table(30, 300), table(0, 200), table(50, 400), table(100, 600)]
    log.write_text("".join(tables))
    steps, seconds, last_rate = report.wall_clock(str(log))
    np.testing.assert_array_equal(steps, [100, 200, 400, 600])
    np.testing.assert_array_equal(seconds, [10, 20, 70, 120])
    assert last_rate == 4.0


@pytest.mark.parametrize("setting", ["", "heads8"])  # a suite with settings keeps a folder per setting
def test_a_record_keeps_the_training_log_and_the_report_reads_its_clock_from_it(tmp_path, setting):
    report = _benchmark_script("calibration_report")
    logs, record = tmp_path / "logs", tmp_path / "record"
    run = logs / setting / "seed_1" / "qmix" / "graphmarl-Combat-3m-v0_1"
    run.mkdir(parents=True)
    np.savez(run / "evaluations.npz", timesteps=np.array([100, 200]), results=np.zeros((2, 4)),
             ep_lengths=np.full((2, 4), 50), successes=np.array([[0, 0, 0, 1], [1, 1, 0, 1]]))
    log_text = "|    time_elapsed     | 10 |\n|    total_timesteps  | 100 |\n" \
        "|    time_elapsed     | 40 |\n|    total_timesteps  | 200 |\n"
    (run.parent / "graphmarl-Combat-3m-v0.train.log").write_text(log_text)
    row = dict(algo="qmix", env="graphmarl/Combat-3m-v0", seed=1, status="ok", run_folder=str(run))
    copied = benchmark.record_run(row, str(logs), str(record))
    packed = record / setting / "seed_1" / "qmix" / "graphmarl-Combat-3m-v0.train.log.gz"
    assert str(packed) in copied
    with benchmark.open_train_log(str(packed)) as handle:
        assert handle.read() == log_text
    first = packed.read_bytes()
    time.sleep(1.1)  # a gzip header's time is in whole seconds
    benchmark.record_run(row, str(logs), str(record))
    assert packed.read_bytes() == first  # recorded again (a resumed grid takes its finished cells): no change
    (recorded,) = report.collect([str(record / setting)])
    assert (recorded["seed"], recorded["final_win"], recorded["hours"]) == (1, 0.75, round(40 / 3600, 2))
    assert recorded["env_steps_per_s"] == 5.0  # 200 steps in 40 s of training


def test_the_calibration_report_takes_the_newest_attempt_of_a_cell(tmp_path):
    report = _benchmark_script("calibration_report")
    for attempt, won in ((1, 0), (2, 1)):  # a run killed and trained again beside its first attempt
        run = tmp_path / "seed_0" / "qmix" / f"graphmarl-Combat-3m-v0_{attempt}"
        run.mkdir(parents=True)
        np.savez(run / "evaluations.npz", timesteps=np.array([100]), results=np.zeros((1, 2)),
                 ep_lengths=np.full((1, 2), 50), successes=np.full((1, 2), won))
    (row,) = report.collect([str(tmp_path)])
    assert (row["map"], row["final_win"]) == ("3m", 1.0)


def test_the_calibration_report_judges_each_map_by_its_target():
    report = _benchmark_script("calibration_report")
    steps = np.array([1_000_000, 1_500_000, 2_000_000])
    assert report.target_columns("2s3z", steps, np.array([0.5, 0.9, 0.95])) == dict(
        target=0.9, steps_to_target=1_500_000, target_met="met")
    assert report.target_columns("3s5z", steps, np.array([0.5, 0.85, 0.75]))["target_met"] == "missed"
    assert report.target_columns("3s5z", steps[:2], np.array([0.5, 0.7])) == dict(
        target=0.8, steps_to_target="", target_met="open")
    assert report.target_columns("8m_vs_9m", steps, np.ones(3)) == dict(target="", steps_to_target="", target_met="")


def test_the_calibration_report_names_a_run_by_its_profile_and_env_options(tmp_path):
    report = _benchmark_script("calibration_report")
    saved = tmp_path / "run_1" / "graphmarl-Combat-3s5z-v0"
    saved.mkdir(parents=True)
    (saved / "config.yml").write_text("!!python/object/apply:collections.OrderedDict\n- - - profile\n    - pymarl2\n")
    args = "!!python/object/apply:collections.OrderedDict\n- - - env_kwargs\n    - {}\n  - - hyperparams\n    - {}\n"
    (saved / "args.yml").write_text(args.format("null", "{}"))
    assert report.run_profile(str(tmp_path / "run_1")) == "pymarl2"
    (saved / "args.yml").write_text(args.format("{spawn_shuffle: false, enemy_pursuit: true}", "{profile: gacg_repo}"))
    assert report.run_profile(str(tmp_path / "run_1")) == "gacg_repo enemy_pursuit=True spawn_shuffle=False"

def test_the_comparison_report_scores_the_newest_run_of_each_cell_at_one_budget(tmp_path):
    stats = _benchmark_script("vd_comparison_report")

    def run(path, rates):
        (tmp_path / path).mkdir(parents=True)
        wins = np.array([[1.0] * round(4 * r) + [0.0] * (4 - round(4 * r)) for r in rates])
        np.savez(tmp_path / path / "evaluations.npz", timesteps=100 * np.arange(1, len(rates) + 1), successes=wins)

    run("seed_0/g2acg/graphmarl-Combat-8m_vs_9m-v0_1", [0.0, 0.0])  # an attempt trained again as _2
    run("seed_0/g2acg/graphmarl-Combat-8m_vs_9m-v0_2", [0.25, 0.5, 1.0])
    run("seed_0/g2acg/graphmarl-Combat-8m_vs_9m-v0_2/resume", [0.0])  # its checkpoint's copy
    run("seed_1/g2acg/graphmarl-Combat-8m_vs_9m-v0_1", [0.5])  # cut off at 100 steps
    run("heads1/seed_0/g2acg/graphmarl-Combat-8m_vs_9m-v0_1", [0.75, 0.75])
    run("seed_0/qmix/graphmarl-Combat-3s5z-v0_1", [1.0, 1.0])
    scores, reached = stats.collect(stats.load_runs([str(tmp_path)]), last=1)
    assert set(scores) == {"g2acg", "g2acg (heads1)", "qmix"}
    np.testing.assert_array_equal(scores["g2acg"]["8m_vs_9m"], [1.0, 0.5])
    assert reached["g2acg"] == [300, 100] and reached["qmix"] == [200]
    runs = stats.load_runs([str(tmp_path)], algos=["g2acg"], maps=["8m_vs_9m"], at_steps=200)
    scores, reached = stats.collect(runs, last=2)
    np.testing.assert_array_equal(scores["g2acg"]["8m_vs_9m"], [0.375])  # seed 1 has not reached 200
    assert set(scores) == {"g2acg", "g2acg (heads1)"} and reached["g2acg"] == [200]
    assert "| g2acg | 1 (8m_vs_9m) | 200 |" in stats.report(scores, reached, reps=50, seed=0)
    scored, left_out = stats.on_shared_maps(stats.load_runs([str(tmp_path)]))
    assert left_out == ["3s5z", "8m_vs_9m"] and scored == []  # qmix shares no map with g2acg
    scored, left_out = stats.on_shared_maps(stats.load_runs([str(tmp_path)], algos=["g2acg"]))
    assert left_out == [] and {run.map for run in scored} == {"8m_vs_9m"}
    (tmp_path / "seed_0/g2acg/graphmarl-Combat-8m_vs_9m-v0_2/benchmark_row.json").write_text("{}")
    table = stats.runs_table(stats.load_runs([str(tmp_path)], maps=["8m_vs_9m"]), at=(200, 300)).splitlines()
    assert table[0].startswith("| map | algorithm | seed | steps reached | at 200 | at 300 | last test | mean (least) from 300 |")
    assert table[2:] == [
        "| 8m_vs_9m | g2acg | 0 | 300 | 50% | 100% | 100% | 100% (100%) | 200 | 300 | finished |",
        "| 8m_vs_9m | g2acg | 1 | 100 |  |  | 50% |  | 100 |  | not finished |",
        "| 8m_vs_9m | g2acg (heads1) | 0 | 200 | 75% |  | 75% |  | 100 |  | not finished |",
    ]
    run("seed_0/qmix/graphmarl-Combat-8m_vs_9m-v0_1", [1.0])
    scored, left_out = stats.on_shared_maps(stats.load_runs([str(tmp_path)]))
    assert left_out == ["3s5z"] and {(run.label, run.map) for run in scored if run.label == "qmix"} == {("qmix", "8m_vs_9m")}


def test_the_g2acg_ablation_changes_one_option_of_the_zoo_entry():
    from sb3_graphmarl.zoo.config import evaluate_kwargs_string, load_hyperparams_file

    entry = load_hyperparams_file(str(REPO / "zoo" / "g2acg.yml"))["graphmarl/Combat-8m_vs_9m-v0"]
    zoo_options = evaluate_kwargs_string(entry["policy_kwargs"])["coordination_kwargs"]
    one_seed = dict(envs=("graphmarl/Combat-8m_vs_9m-v0",), seeds=(0,))
    cells = benchmark.grid_cells(dataclasses.replace(SUITES["g2acg_ablation"], **one_seed), "logs")
    (paper_cell,) = [cell for cell in cells if cell.setting == ""]
    # The paper's best setting is the zoo's entry, run as g2acg_paper's G2ACG cell on the map (so taken from it).
    assert "-params" not in paper_cell.command
    assert paper_cell in benchmark.grid_cells(dataclasses.replace(SUITES["g2acg_paper"], **one_seed), "logs")
    variants = {"": zoo_options}
    for cell in cells:
        if cell.setting:
            value = cell.command[cell.command.index("-params") + 1]
            key, _, text = value.partition(":")
            assert key == "policy_kwargs"
            variants[cell.setting] = evaluate_kwargs_string(text)["coordination_kwargs"]
    assert set(zoo_options) == set(variants["heads1"])
    for name, options in variants.items():
        changed = {k for k in zoo_options if options[k] != zoo_options[k]}
        assert changed <= {"heads", "n_layers"} and len(changed) == (1 if name else 0), (name, changed)
    assert {options["heads"] for options in variants.values()} == {1, 8}
    assert {options["n_layers"] for options in variants.values()} == {1, 2, 3, 4}


def test_a_setting_runs_only_the_algorithms_it_is_defined_for():
    plateau = dataclasses.replace(SUITES["soft_ac_plateau"], algos=("maac", "mahgac"), seeds=(0,))
    centred = dataclasses.replace(plateau, settings=tuple(s for s in plateau.settings if s.name == "centred_4updates"))
    commands = {cell.algo: cell.command for cell in benchmark.grid_cells(centred, "logs")}
    assert commands["mahgac"][commands["mahgac"].index("--algo") + 1] == "mahgac"
    for command in commands.values():  # the same team and factor for both soft actor-critics
        assert list(command[command.index("--env-kwargs"):][:3]) == ["--env-kwargs", "N:3", "n_max:3"]
        assert list(command[command.index("-params") + 1:][:2]) == ["reward_centering:True", "gradient_steps:4"]
    # MAAC's actor inputs are not MAHGAC's: a mahgac run named "teammates" would train something else
    teammates = dataclasses.replace(plateau, settings=tuple(s for s in plateau.settings if s.name == "teammates"))
    with pytest.raises(ValueError, match=r"'teammates'.*not for \['mahgac'\]"):
        benchmark.grid_cells(teammates, "logs")
    with pytest.raises(ValueError, match=r"'heads1'.*not for \['qmix'\]"):
        benchmark.grid_cells(dataclasses.replace(SUITES["g2acg_ablation"], algos=("g2acg", "qmix")), "logs")


def test_a_fixed_length_plateau_variant_trains_to_the_time_limit_and_tests_as_the_others():
    one_seed = dict(seeds=(0,), envs=("graphmarl/PolygonFormation-v0",))
    cells = {cell.setting: cell.command for cell in benchmark.grid_cells(
        dataclasses.replace(SUITES["soft_ac_plateau"], **one_seed), "logs")}
    fixed, base = cells["teammates_centred_4updates_fixed_length"], cells["teammates_centred_4updates"]

    def flag_values(command: list[str], flag: str) -> list[str]:
        start = command.index(flag) + 1
        end = next((i for i in range(start, len(command)) if command[i].startswith("-")), len(command))
        return list(command[start:end])

    assert flag_values(fixed, "--env-kwargs") == ["N:3", "n_max:3", "terminate_on_success:False"]
    assert flag_values(fixed, "--eval-env-kwargs") == flag_values(base, "--env-kwargs") == ["N:3", "n_max:3"]
    assert "--eval-env-kwargs" not in base
    assert flag_values(fixed, "-params") == flag_values(base, "-params")


def test_settings_pick_variants_of_a_suite(tmp_path, capsys):
    rows = benchmark.benchmark_command(
        ["--suite", "soft_ac_plateau", "--settings", "teammates", "cpu", "--status", "-f", str(tmp_path)]
    )
    assert {(row["settings"], row["env"]) for row in rows} == {
        (setting, env) for setting in ("cpu", "teammates") for env in SUITES["soft_ac_plateau"].envs
    }
    with pytest.raises(SystemExit):
        benchmark.benchmark_command(
            ["--suite", "soft_ac_plateau", "--settings", "tammates", "--status", "-f", str(tmp_path)]
        )
    assert "['tammates'] are not variants of the suite" in capsys.readouterr().err


def test_the_maac_cross_check_names_a_wrong_clone_and_feeds_each_agent_its_entity_graph(tmp_path):
    cross_check = _benchmark_script("cross_check_maac")
    with pytest.raises(SystemExit, match="not a clone of shariqiqbal2810/MAAC"):
        cross_check.load_reference(str(tmp_path))
    from sb3_graphmarl.adapters import make_joint_vec_env

    env = make_joint_vec_env("graphmarl/PolygonFormation-v0", n_envs=2, seed=0, env_kwargs=dict(N=3, n_max=3))
    obs = env.reset()
    env.close()
    inputs = cross_check.agent_inputs(obs)
    assert inputs.shape == (2, 3, obs["obs"].shape[-1] + int(np.prod(obs["entities"].shape[2:])))
    np.testing.assert_array_equal(inputs[1, 2, :6], obs["obs"][1, 2])
    np.testing.assert_array_equal(inputs[1, 2, 6:], obs["entities"][1, 2].ravel())
