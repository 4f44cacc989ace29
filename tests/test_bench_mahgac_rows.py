"""The row file of benchmarks/bench_mahgac.py: several processes of one study keep each other's rows."""

import importlib.util
import json
import multiprocessing
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_mahgac.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_mahgac", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def append_rows(path: str, first: int, count: int) -> None:
    spec = importlib.util.spec_from_file_location("bench_mahgac", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for seed in range(first, first + count):
        module.append_row(Path(path), {"seed": seed}, keep_existing=True)


def test_a_fresh_study_replaces_the_file_and_later_rows_keep_the_others(bench, tmp_path):
    path = tmp_path / "table.json"
    path.write_text(json.dumps([{"seed": "old study"}]))
    assert bench.append_row(path, {"seed": 0}, keep_existing=False) == [{"seed": 0}]
    path.write_text(json.dumps([{"seed": 0}, {"seed": "another process"}]))  # written meanwhile
    rows = bench.append_row(path, {"seed": 1}, keep_existing=True)
    assert rows == [{"seed": 0}, {"seed": "another process"}, {"seed": 1}]
    assert json.loads(path.read_text()) == rows


def test_concurrent_processes_lose_no_row(tmp_path):
    path = tmp_path / "table.json"
    context = multiprocessing.get_context("spawn")
    workers = [context.Process(target=append_rows, args=(str(path), 100 * k, 50)) for k in range(3)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(timeout=120)
        assert worker.exitcode == 0
    seeds = sorted(row["seed"] for row in json.loads(path.read_text()))
    assert seeds == sorted(100 * k + i for k in range(3) for i in range(50))
