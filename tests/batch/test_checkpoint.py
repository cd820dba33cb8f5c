"""A stopped Monte Carlo resumes from its checkpoint: finished runs are kept, not redone."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from horizon_nav.batch.checkpoint import CheckpointMismatch, RunCheckpoint, checkpoint_path
from horizon_nav.batch.parallel import map_runs

CALLS: list[int] = []
FAIL_AT: list[int] = []  # a run index where the "machine" goes down


def square(cfg: dict[str, Any], index: int) -> dict[str, Any]:
    CALLS.append(index)
    if index in FAIL_AT:
        raise RuntimeError("the machine went down")
    return {"index": index, "value": cfg["k"] * index * index}


def _run(cp: RunCheckpoint, cfg: dict[str, Any], runs: int) -> list[dict[str, Any]]:
    done = cp.load()
    cp.start(cfg)
    return map_runs(square, cfg, runs, done=done, on_record=cp.append)


def test_a_stopped_run_set_resumes_without_redoing_finished_runs(tmp_path: Path) -> None:
    path = checkpoint_path(tmp_path / "out.json")
    assert path.name == "out.json.runs.jsonl"
    cfg = {"k": 3, "runs": 6}
    CALLS.clear()
    FAIL_AT[:] = [4]
    try:
        with pytest.raises(RuntimeError, match="went down"):
            _run(RunCheckpoint(path, cfg), cfg, 6)
    finally:
        FAIL_AT.clear()
    assert CALLS == [0, 1, 2, 3, 4]
    assert sorted(RunCheckpoint(path, cfg).load()) == [0, 1, 2, 3]
    CALLS.clear()
    records = _run(RunCheckpoint(path, cfg), cfg, 6)
    assert CALLS == [4, 5]
    assert [r["index"] for r in records] == list(range(6))
    assert [r["value"] for r in records] == [3 * i * i for i in range(6)]


def test_more_runs_grow_the_same_set_and_fewer_take_a_prefix(tmp_path: Path) -> None:
    path = tmp_path / "o.json.runs.jsonl"
    cfg = {"k": 2, "runs": 3}
    CALLS.clear()
    assert [r["value"] for r in _run(RunCheckpoint(path, cfg), cfg, 3)] == [0, 2, 8]
    more = {**cfg, "runs": 5}  # the count is not part of what a run computes
    CALLS.clear()
    assert [r["value"] for r in _run(RunCheckpoint(path, more), more, 5)] == [0, 2, 8, 18, 32]
    assert CALLS == [3, 4]
    CALLS.clear()
    assert len(_run(RunCheckpoint(path, cfg), cfg, 2)) == 2 and CALLS == []


def test_a_line_cut_by_a_shutdown_is_redone_and_the_file_stays_readable(tmp_path: Path) -> None:
    path = tmp_path / "o.json.runs.jsonl"
    cfg = {"k": 1, "runs": 3}
    _run(RunCheckpoint(path, cfg), cfg, 2)
    with open(path, "a", encoding="utf-8") as f:
        f.write('{"index": 2, "val')  # the power went off mid-line
    CALLS.clear()
    records = _run(RunCheckpoint(path, cfg), cfg, 3)
    assert CALLS == [2] and [r["value"] for r in records] == [0, 1, 4]
    lines = path.read_text().splitlines()
    assert json.loads(lines[-1])["index"] == 2  # the next record started on its own line


def test_another_configuration_is_refused_with_what_to_do(tmp_path: Path) -> None:
    path = tmp_path / "o.json.runs.jsonl"
    _run(RunCheckpoint(path, {"k": 1, "runs": 2}), {"k": 1, "runs": 2}, 2)
    with pytest.raises(CheckpointMismatch, match=r"another configuration.*delete it"):
        RunCheckpoint(path, {"k": 5, "runs": 2}).load()
    path.write_text("not a checkpoint\n")
    with pytest.raises(CheckpointMismatch, match="not a run checkpoint"):
        RunCheckpoint(path, {"k": 1, "runs": 2}).load()


def test_a_full_disk_says_the_runs_are_kept_and_how_to_go_on(tmp_path: Path) -> None:
    cp = RunCheckpoint(Path("/dev/full"), {"k": 1})
    with pytest.raises(OSError, match="free space there and run the same command again"):
        cp.append({"index": 0})
