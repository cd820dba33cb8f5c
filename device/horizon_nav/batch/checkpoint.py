"""A long Monte Carlo's finished runs, kept on disk as they finish, so a stopped run set resumes.

10,000 integrity runs take hours on two cores; a machine that shuts down, a Ctrl-C or a full
disk must not cost the runs already done. Each finished record is one JSON line appended to the
checkpoint (flushed and synced), after a first line that holds the run set's configuration.
Running the same command again reuses the records whose configuration matches, whatever the
run count: every run draws its randomness from (seed, index) alone, so a set of 2,000 runs
grows to 10,000 by asking for 10,000. A line cut short by a shutdown is dropped and rerun.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

# configuration keys that do not change what a run computes: the count only says how many
KEYS_NOT_IN_A_RUN = ("runs",)


class CheckpointMismatch(ValueError):
    """The checkpoint on disk was made by a different configuration."""


class RunCheckpoint:
    """Finished runs of one configuration in ``path`` (JSON lines, module docstring)."""

    def __init__(self, path: Path, config: dict[str, Any]) -> None:
        self.path = path
        self._key = _run_key(config)

    def load(self) -> dict[int, dict[str, Any]]:
        """The records already in the checkpoint, by index (empty when there is none).
        Raises `CheckpointMismatch` when it holds another configuration's runs."""
        if not self.path.is_file():
            return {}
        with open(self.path, encoding="utf-8") as f:
            lines = f.read().splitlines()
        if not lines:
            return {}
        try:
            head = json.loads(lines[0])
        except json.JSONDecodeError:
            head = None
        if not isinstance(head, dict) or "checkpoint_of" not in head:
            raise CheckpointMismatch(
                f"{self.path} is not a run checkpoint: move it away or choose another --json"
            )
        if _run_key(head["checkpoint_of"]) != self._key:
            raise CheckpointMismatch(
                f"{self.path} holds runs of another configuration (another DEM, region, seed "
                "or option): delete it to start afresh, or choose another --json path"
            )
        out: dict[int, dict[str, Any]] = {}
        for line in lines[1:]:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue  # the last line of a run set stopped mid-write: that run is redone
            if isinstance(rec, dict) and isinstance(rec.get("index"), int):
                out[rec["index"]] = rec
        return out

    def start(self, config: dict[str, Any]) -> None:
        """Begin the file with the configuration unless it already holds this one's runs."""
        if self.path.is_file() and self.path.stat().st_size > 0:
            self._repair_tail()
            return
        self._write(json.dumps({"checkpoint_of": config}, allow_nan=False) + "\n")

    def append(self, record: dict[str, Any]) -> None:
        """Add one finished run (on disk before this returns)."""
        self._write(json.dumps(record, allow_nan=False) + "\n")

    def remove(self) -> None:
        """Drop the checkpoint once the full result is written."""
        self.path.unlink(missing_ok=True)

    def _repair_tail(self) -> None:
        """End a line cut short by a shutdown so the next record starts on its own line."""
        with open(self.path, "rb") as f:
            f.seek(-1, os.SEEK_END)
            last = f.read(1)
        if last != b"\n":
            self._write("\n")

    def _write(self, text: str) -> None:
        try:
            with open(self.path, "a", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            raise OSError(
                f"cannot write the run checkpoint {self.path}: {exc}. The runs finished so far "
                "are kept in it: free space there and run the same command again to go on"
            ) from exc


def checkpoint_path(json_out: Path) -> Path:
    """Where the runs of a result file are kept while it is made: beside it."""
    return json_out.with_name(f"{json_out.name}.runs.jsonl")


def _run_key(config: dict[str, Any]) -> str:
    return json.dumps({k: v for k, v in config.items() if k not in KEYS_NOT_IN_A_RUN},
                      sort_keys=True)  # fmt: skip
