"""benchmarks/bench_mahgac.py as a long study: processes sharing its row file keep each other's rows, and
its workers do not outlive it."""

import importlib.util
import json
import multiprocessing
import os
import sys
import time
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_mahgac.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_mahgac", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def append_rows(bench, path: Path, first: int, count: int) -> None:
    for seed in range(first, first + count):
        bench.append_row(path, {"seed": seed}, keep_existing=True)


def test_a_fresh_study_replaces_the_file_and_later_rows_keep_the_others(bench, tmp_path):
    path = tmp_path / "table.json"
    path.write_text(json.dumps([{"seed": "old study"}]))
    assert bench.append_row(path, {"seed": 0}, keep_existing=False) == [{"seed": 0}]
    path.write_text(json.dumps([{"seed": 0}, {"seed": "another process"}]))  # written meanwhile
    rows = bench.append_row(path, {"seed": 1}, keep_existing=True)
    assert rows == [{"seed": 0}, {"seed": "another process"}, {"seed": 1}]
    assert json.loads(path.read_text()) == rows


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs fork")
def test_concurrent_processes_lose_no_row(bench, tmp_path):
    path = tmp_path / "table.json"
    context = multiprocessing.get_context("fork")  # the children only write JSON: no torch state matters
    workers = [context.Process(target=append_rows, args=(bench, path, 100 * k, 50)) for k in range(3)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(timeout=120)
        assert worker.exitcode == 0
    seeds = sorted(row["seed"] for row in json.loads(path.read_text()))
    assert seeds == sorted(100 * k + i for k in range(3) for i in range(50))


def gone(pid: int) -> bool:
    """The process has ended (a zombie waiting for its new parent to reap it counts as ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1].startswith("Z")
    except FileNotFoundError:
        return True


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc, uses fork")
def test_a_worker_ends_when_its_study_process_is_gone(bench):
    read, write = os.pipe()
    study = os.fork()
    if study == 0:
        study_pid = os.getpid()
        worker = os.fork()
        if worker == 0:
            bench.exit_with_parent(study_pid, poll_seconds=0.05)
            time.sleep(30)  # a run that would go on without its study
            os._exit(0)
        os.write(write, str(worker).encode())
        os._exit(0)  # the study is killed
    os.waitpid(study, 0)
    worker = int(os.read(read, 32))
    deadline = time.monotonic() + 10
    while not gone(worker) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert gone(worker)


def test_a_cut_off_run_goes_on_from_its_last_checkpoint(bench, tmp_path, monkeypatch, capsys):
    """``learn_with_checkpoints``: after a crash, ``--resume`` loads the last checkpoint, trains the steps
    left, and lists where it resumed; without ``--resume`` a left checkpoint is discarded."""
    import argparse

    args = argparse.Namespace(
        out=tmp_path / "study", resume=False, checkpoint_every=96, n_envs=12, timesteps=288, profile="cpu",
        no_agent_id=True, quick=True, device="cpu",
    )
    job = ("maac", "cooperative_navigation", 3, 0)
    save = bench.CheckpointFolder.save
    saves = []

    def save_then_crash(self, model, progress):
        if saves:
            raise KeyboardInterrupt("power cut")
        saves.append(model.num_timesteps)
        return save(self, model, progress)

    with monkeypatch.context() as patch:
        patch.setattr(bench.CheckpointFolder, "save", save_then_crash)
        model, _ = bench.build(*job[:3], args.n_envs, job[3], True, "cpu", "cpu", False)
        with pytest.raises(KeyboardInterrupt):
            bench.learn_with_checkpoints(model, job, args)
    assert saves == [96]
    args.resume = True
    model, _ = bench.build(*job[:3], args.n_envs, job[3], True, "cpu", "cpu", False)
    model, seconds, resumed_at = bench.learn_with_checkpoints(model, job, args)
    assert "resuming at team step 96" in capsys.readouterr().out
    assert resumed_at == [96] and model.num_timesteps == 288 and seconds > 0
    args.resume = False  # a new study: the checkpoint left (at 192) is not taken
    model, _ = bench.build(*job[:3], args.n_envs, job[3], True, "cpu", "cpu", False)
    model, _, resumed_at = bench.learn_with_checkpoints(model, job, args)
    assert resumed_at == [] and model.num_timesteps == 288


@pytest.mark.skipif(sys.platform == "win32", reason="claims need fcntl")
def test_a_claimed_run_is_held_until_released(bench, tmp_path):
    import argparse

    args = argparse.Namespace(out=tmp_path / "study")
    job = ("maac", "cooperative_navigation", 3, 0)
    claim = bench.claim_run(job, args)
    assert claim is not None and bench.claim_run(job, args) is None  # held: no second claimant
    assert bench.claim_run(("maac", "cooperative_navigation", 3, 1), args) is not None  # other runs are free
    bench.release_run(claim, finished=False)
    again = bench.claim_run(job, args)  # an unfinished run can be claimed again, on the same file
    assert again is not None and Path(again.name).exists()
    bench.release_run(again, finished=True)
    assert not Path(again.name).exists()


@pytest.mark.skipif(sys.platform == "win32", reason="claims need fcntl")
def test_processes_sharing_a_study_skip_the_runs_another_one_holds(bench, tmp_path):
    """Two random-team runs; this test holds seed 0's claim as another process would, so the study
    runs seed 1 only, and a second study (with ``--resume``) then runs seed 0 only."""
    import argparse
    import subprocess

    out = tmp_path / "study"
    command = [
        sys.executable, str(SCRIPT), "--part", "scale", "--algos", "random", "--sizes", "3", "--seeds", "2",
        "--quick", "--out", str(out), "--resume",
    ]
    args = argparse.Namespace(out=tmp_path / "study_quick")  # where --quick puts the study
    held = bench.claim_run(("random", "cooperative_navigation", 3, 0), args)
    first = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    assert "another process is running it, skipped" in first.stdout
    rows = json.loads((tmp_path / "study_quick.json").read_text())
    assert [row["seed"] for row in rows] == [1]
    bench.release_run(held, finished=False)
    second = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stderr
    rows = json.loads((tmp_path / "study_quick.json").read_text())
    assert sorted(row["seed"] for row in rows) == [0, 1]  # seed 1 kept, not run again
    assert not (tmp_path / "study_quick_checkpoints").exists()  # every claim of a finished run is gone
