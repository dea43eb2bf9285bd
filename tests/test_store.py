"""Results directories (uavqirl.experiments.store, atomic, locks, shards).

Atomic files, the owner-naming lock, generations.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import pytest

import uavqirl.experiments.atomic as atomic
import uavqirl.experiments.shards as shards
from uavqirl.experiments.store import (
    ResultsDir,
    StaleGenerationError,
    StoreError,
    atomic_write,
    atomic_write_bytes,
    atomic_write_text,
    finished_ids,
    finished_runs,
    read_generation,
    read_json,
    write_json,
    write_run_shard,
)

SPEC = {"kind": "sweep", "fingerprint": "f1", "source": "a.toml"}
OTHER = {"kind": "sweep", "fingerprint": "f2", "source": "b.toml"}


def write_run_file(directory: Path, generation: int, rec: dict[str, Any]) -> None:
    """One run, written as a shard of its own."""
    write_run_shard(directory, generation, [rec])


def record(run_id: str, value: float = 1.0) -> dict[str, Any]:
    return {"run_id": run_id, "final_return": value}


def leftovers(folder: Path) -> list[str]:
    """Temporary files anywhere under ``folder``."""
    return sorted(p.name for p in folder.rglob("*.tmp"))


# ---------------------------------------------------------------------------------------------
# Atomic files
# ---------------------------------------------------------------------------------------------
def test_atomic_write_creates_and_replaces(tmp_path: Path) -> None:
    target = tmp_path / "deep" / "er" / "file.txt"
    atomic_write_text(target, "one")
    assert target.read_text() == "one"
    atomic_write_bytes(target, b"two")
    assert target.read_bytes() == b"two"
    assert leftovers(tmp_path) == []
    # Made with the usual permissions (0o666 & ~umask), readable by others where umask allows.
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_failed_rename_leaves_no_file_and_no_temporary(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "file.json"
    write_json(target, {"old": 1})

    def failing_replace(src: Any, dst: Any) -> None:
        raise OSError("disk on fire")

    monkeypatch.setattr(atomic.os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk on fire"):
        write_json(target, {"new": 2})
    with pytest.raises(OSError, match="disk on fire"):
        write_json(tmp_path / "fresh.json", {"new": 2})
    assert read_json(target) == {"old": 1}
    assert not (tmp_path / "fresh.json").exists()
    assert leftovers(tmp_path) == []


class _HalfWriter:
    """A file object whose write puts half the data on disk, then fails."""

    def __init__(self, fh: Any) -> None:
        self.fh = fh

    def __enter__(self) -> _HalfWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.fh.close()

    def write(self, data: bytes) -> int:
        self.fh.write(data[: len(data) // 2])
        self.fh.flush()
        raise OSError("no space left on device")

    def __getattr__(self, name: str) -> Any:
        return getattr(self.fh, name)


def test_failed_write_leaves_no_partial_file(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    real_open = open
    target = tmp_path / "runs" / "abc.json"
    atomic_write_text(target, "old content")
    monkeypatch.setattr("builtins.open",
                        lambda *a, **k: _HalfWriter(real_open(*a, **k)))
    with pytest.raises(OSError, match="no space left"):
        atomic_write_text(target, "new content that is long")
    with pytest.raises(OSError, match="no space left"):
        atomic_write_text(tmp_path / "runs" / "new.json", "new content that is long")
    monkeypatch.undo()
    assert target.read_text() == "old content"
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["abc.json"]


def test_streamed_write_that_fails_leaves_the_old_file(tmp_path: Path) -> None:
    target = tmp_path / "policy.npz"
    assert atomic_write(target, lambda fh: fh.write(b"old")) == target

    def stream(fh: Any) -> None:
        fh.write(b"new, partial")
        raise RuntimeError("killed mid-stream")

    with pytest.raises(RuntimeError, match="mid-stream"):
        atomic_write(target, stream)
    assert target.read_bytes() == b"old"
    assert leftovers(tmp_path) == []


def test_write_json_refuses_nan_and_writes_nothing(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="JSON compliant"):
        write_json(tmp_path / "x.json", {"v": float("nan")})
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# Opening a directory
# ---------------------------------------------------------------------------------------------
def test_fresh_directory_is_created(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b"
    with ResultsDir(out, SPEC) as rd:
        assert rd.generation == 1
        assert read_json(out / "spec.json") == SPEC
        state = read_json(out / "state.json")
        assert state["generation"] == 1
        assert state["finished"] is False
        assert state["owner"]["pid"] == os.getpid()
        assert json.loads((out / "lock").read_text())["pid"] == os.getpid()
        assert (out / "runs").is_dir()
        assert rd.done() == set()
        rd.write_runs([record("r1")])
        assert rd.done() == {"r1"}
    assert read_json(out / "state.json")["finished"] is True
    assert finished_runs(out) == {"r1": {"run_id": "r1", "final_return": 1.0, "generation": 1}}


def test_second_open_in_the_same_process_is_refused(tmp_path: Path) -> None:
    # flock belongs to an open file description: a second open() conflicts even in one process.
    first = ResultsDir(tmp_path, SPEC)
    first.open()
    try:
        with pytest.raises(StoreError) as info:
            ResultsDir(tmp_path, SPEC, resume=True).open()
        message = str(info.value)
        assert f"in use by a live sweep (pid {os.getpid()} on {socket.gethostname()}" in message
        assert "choose another --out" in message
        first.write_runs([record("r1")])  # the refused opening changed nothing
        assert read_generation(tmp_path) == 1
    finally:
        first.close(finished=False)
    with ResultsDir(tmp_path, SPEC, resume=True) as second:
        assert second.generation == 2


HOLDER = textwrap.dedent("""
    import sys, time
    from uavqirl.experiments.store import ResultsDir
    rd = ResultsDir(sys.argv[1], {"kind": "sweep", "fingerprint": "f1", "source": "a.toml"})
    rd.open()
    rd.write_runs([{"run_id": "from-child", "final_return": 0.0}])
    print("ready", flush=True)
    time.sleep(120)
""")


def test_live_owner_in_another_process_then_killed(tmp_path: Path) -> None:
    out = tmp_path / "out"
    child = subprocess.Popen([sys.executable, "-c", HOLDER, str(out)], stdout=subprocess.PIPE,
                             text=True)
    try:
        assert child.stdout is not None
        assert child.stdout.readline().strip() == "ready"
        for resume in (False, True):
            with pytest.raises(StoreError) as info:
                ResultsDir(out, SPEC, resume=resume).open()
            assert f"in use by a live sweep (pid {child.pid} on {socket.gethostname()}" \
                in str(info.value)
        child.kill()  # SIGKILL: no clean-up of any kind
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        if child.stdout is not None:
            child.stdout.close()
    assert read_json(out / "state.json")["finished"] is False
    with pytest.raises(StoreError, match=r"holds an interrupted sweep of this file; use "
                                         r"--resume to continue it, or choose another --out"):
        ResultsDir(out, SPEC).open()
    with ResultsDir(out, SPEC, resume=True) as rd:
        assert rd.generation == 2
        assert rd.done() == {"from-child"}  # the dead sweep's finished runs are kept
        assert read_json(out / "state.json")["owner"]["pid"] == os.getpid()
        # The dead sweep's generation can no longer write.
        with pytest.raises(StaleGenerationError, match="generation 1 was superseded by 2"):
            write_run_file(out, 1, record("orphan"))
    assert read_json(out / "state.json") | {"owner": None} == {
        "generation": 2, "finished": True, "owner": None}


def test_generations_increase_with_each_opening(tmp_path: Path) -> None:
    for expected in (1, 2, 3):
        with ResultsDir(tmp_path, SPEC, resume=True) as rd:
            assert rd.generation == expected == read_generation(tmp_path)


def test_stale_writer_writes_nothing(tmp_path: Path) -> None:
    with ResultsDir(tmp_path, SPEC) as rd:
        rd.write_runs([record("kept")])
    with ResultsDir(tmp_path, SPEC, resume=True) as rd:
        for old in (0, 1, 3):
            with pytest.raises(StaleGenerationError):
                write_run_file(tmp_path, old, record("kept", value=99.0))
            with pytest.raises(StaleGenerationError):
                write_run_file(tmp_path, old, record("new"))
        assert finished_runs(tmp_path) == {
            "kept": {"run_id": "kept", "final_return": 1.0, "generation": 1}}
        assert leftovers(tmp_path) == []
        write_run_file(tmp_path, rd.generation, record("new"))
    assert finished_ids(tmp_path) == {"kept", "new"}
    assert finished_runs(tmp_path)["new"]["generation"] == 2


def test_a_directory_removed_under_a_writer_is_stale(tmp_path: Path) -> None:
    with pytest.raises(StaleGenerationError, match="not a results directory any more"):
        write_run_file(tmp_path / "gone", 1, record("x"))
    assert not (tmp_path / "gone").exists()


def test_takeover_waits_for_a_writer_in_the_middle_of_its_rename(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # An orphaned writer that has checked its generation is inside the writers' lock; the
    # takeover raises the generation only after it is done, so the check cannot go stale.
    first = ResultsDir(tmp_path, SPEC)
    first.open()
    first.close(finished=False)  # the owner died: its workers may still be writing
    inside, real = threading.Event(), shards.atomic_write

    def slow_write(path: Path, write: Any, **options: Any) -> Path:
        inside.set()
        time.sleep(0.3)
        return real(path, write, **options)

    monkeypatch.setattr(shards, "atomic_write", slow_write)  # what write_run_shard calls
    worker = threading.Thread(target=write_run_file, args=(tmp_path, 1, record("late")))
    worker.start()
    assert inside.wait(5)
    with ResultsDir(tmp_path, SPEC, resume=True) as rd:
        assert finished_ids(tmp_path) == {"late"}  # written before the takeover
        assert rd.generation == 2
    worker.join()


def test_a_different_sweep_is_refused(tmp_path: Path) -> None:
    with ResultsDir(tmp_path, SPEC) as rd:
        rd.write_runs([record("r1")])
    for resume in (False, True):
        with pytest.raises(StoreError) as info:
            ResultsDir(tmp_path, OTHER, resume=resume).open()
        assert str(info.value) == (
            f"{tmp_path}: holds the results of a different sweep (made by a.toml, whose runs "
            "differ from b.toml's); choose another --out")
    assert read_json(tmp_path / "spec.json") == SPEC
    assert read_generation(tmp_path) == 1
    assert finished_ids(tmp_path) == {"r1"}


def test_force_replaces_a_reproduction(tmp_path: Path) -> None:
    repro = {"kind": "reproduce", "fingerprint": "p1", "source": "reproduce fig3"}
    with ResultsDir(tmp_path, repro) as rd:
        rd.write_runs([record("r1")])
        (tmp_path / "policies").mkdir()
        (tmp_path / "policies" / "r1.npz").write_bytes(b"x")
    changed = {**repro, "fingerprint": "p2"}
    with pytest.raises(StoreError, match=r"different reproduce .*another --out \(or --force "
                                         r"to replace it\)"):
        ResultsDir(tmp_path, changed).open()
    with pytest.raises(StoreError, match=r"--resume to continue it \(or --force"):
        ResultsDir(tmp_path, repro).open()
    with ResultsDir(tmp_path, changed, force=True) as rd:
        assert rd.generation == 2
        assert rd.done() == set()
        assert not (tmp_path / "policies").exists()
        assert read_json(tmp_path / "spec.json") == changed
    with ResultsDir(tmp_path, changed, force=True) as rd:  # same spec: cleared again
        rd.write_runs([record("r2")])
    with ResultsDir(tmp_path, changed, force=True) as rd:
        assert rd.done() == set()
        assert rd.generation == 4


def test_finished_and_interrupted_are_recorded(tmp_path: Path) -> None:
    with ResultsDir(tmp_path, SPEC):
        pass
    assert read_json(tmp_path / "state.json")["finished"] is True
    with pytest.raises(StoreError, match="holds a finished sweep of this file; use --resume"):
        ResultsDir(tmp_path, SPEC).open()
    with pytest.raises(KeyboardInterrupt), ResultsDir(tmp_path, SPEC, resume=True):
        raise KeyboardInterrupt
    assert read_json(tmp_path / "state.json")["finished"] is False
    with pytest.raises(StoreError, match="holds an interrupted sweep"):
        ResultsDir(tmp_path, SPEC).open()


def test_temporary_files_of_killed_writers_are_cleaned_up(tmp_path: Path) -> None:
    with ResultsDir(tmp_path, SPEC) as rd:
        rd.write_runs([record("r1")])
    junk = [tmp_path / "runs" / ".r2.json.1a2b3c.tmp", tmp_path / ".state.json.4d5e6f.tmp"]
    for p in junk:
        p.write_text('{"run_id": "r2"')
    assert finished_ids(tmp_path) == {"r1"}  # never read as runs
    assert list(finished_runs(tmp_path)) == ["r1"]
    with ResultsDir(tmp_path, SPEC, resume=True):
        assert leftovers(tmp_path) == []
    assert finished_ids(tmp_path) == {"r1"}


def test_a_folder_that_is_not_a_results_directory_is_refused(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    for resume in (False, True):
        with pytest.raises(StoreError, match="exists, is not empty and is not a uavqirl "
                                             "results directory; choose another --out"):
            ResultsDir(tmp_path, SPEC, resume=resume).open()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]  # nothing added
    with pytest.raises(StoreError, match="exists and is not a directory"):
        ResultsDir(tmp_path / "notes.txt", SPEC).open()


def test_a_directory_that_cannot_be_created_is_refused(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(StoreError, match="cannot create the results directory or its lock"):
        ResultsDir(tmp_path / "file" / "out", SPEC).open()


def test_a_creator_that_died_before_its_spec_left_a_fresh_directory(tmp_path: Path) -> None:
    (tmp_path / "lock").write_text("")
    write_json(tmp_path / "state.json", {"generation": 4, "finished": False, "owner": None})
    (tmp_path / "runs").mkdir()
    with ResultsDir(tmp_path, SPEC) as rd:
        assert rd.generation == 5  # generations never go back
    assert read_json(tmp_path / "spec.json") == SPEC


def test_close_is_idempotent_and_runs_are_listed_in_id_order(tmp_path: Path) -> None:
    rd = ResultsDir(tmp_path, SPEC)
    rd.open()
    for run_id in ("b", "c", "a"):
        rd.write_runs([record(run_id)])
    assert [r["run_id"] for r in rd.runs()] == ["a", "b", "c"]
    rd.close(finished=True)
    rd.close(finished=False)
    assert read_json(tmp_path / "state.json")["finished"] is True


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork is used on Linux only")
def test_local_workers_are_forked_only_from_a_single_threaded_process() -> None:
    from uavqirl.experiments.backends import start_method

    alone = threading.active_count() == 1
    assert start_method() == ("fork" if alone else "spawn")
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert start_method() == "spawn"  # a fork could copy a lock that thread holds
    finally:
        stop.set()
        other.join()
    assert start_method() == ("fork" if alone else "spawn")
