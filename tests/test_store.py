"""Results directories (uavqirl.experiments.storage.store, atomic, locks, shards).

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
import types
from pathlib import Path
from typing import Any

import pytest

import uavqirl.experiments.storage.atomic as atomic
import uavqirl.experiments.storage.shards as shards
from uavqirl.experiments.runs import CONVERGENCE_KEYS
from uavqirl.experiments.storage.store import (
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


NO_CONVERGENCE = dict.fromkeys(CONVERGENCE_KEYS)
"""What a read adds to these records, which predate the convergence figures and lack their
inputs (`uavqirl.experiments.runs.with_convergence`)."""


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
    assert finished_runs(out) == {"r1": {"run_id": "r1", "final_return": 1.0, "generation": 1,
                                         **NO_CONVERGENCE}}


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
    from uavqirl.experiments.storage.store import ResultsDir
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
            "kept": {"run_id": "kept", "final_return": 1.0, "generation": 1,
                     **NO_CONVERGENCE}}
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
def test_local_workers_are_forked_only_from_a_single_threaded_process(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from uavqirl.experiments.sweeps.backends import start_method

    # JAX runs threads of its own once imported (a test before this one may have imported it)
    alone = threading.active_count() == 1 and "jax" not in sys.modules
    assert start_method() == ("fork" if alone else "spawn")
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "jax", types.ModuleType("jax"))
        assert start_method() == "spawn"
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert start_method() == "spawn"  # a fork could copy a lock that thread holds
    finally:
        stop.set()
        other.join()
    assert start_method() == ("fork" if alone else "spawn")


# ---------------------------------------------------------------------------------------------
# Damaged files: checksums, reports, redone runs
# ---------------------------------------------------------------------------------------------
GOLDEN_SWEEP_DIR = Path(__file__).parent / "golden" / "sweep-dir"


def flip_bit(path: Path, bit: int) -> None:
    """Flip one bit of a file in place."""
    data = bytearray(path.read_bytes())
    data[bit // 8] ^= 1 << (bit % 8)
    path.write_bytes(bytes(data))


def series_record(run_id: str) -> dict[str, Any]:
    return {"run_id": run_id, "final_return": 2.5, "curves": {"return": [1.0, 2.0, 3.5]},
            "trajectory": [[0, 1], [1, 1]]}


def test_every_flipped_bit_and_every_cut_of_a_shard_is_detected(tmp_path: Path) -> None:
    with ResultsDir(tmp_path, SPEC) as store:
        path = write_run_shard(tmp_path, store.generation,
                               [series_record("a"), series_record("b")])
    assert path is not None
    good = path.read_bytes()
    assert shards.shard_is_verified(path)
    assert good[-79:].startswith(shards.CHECKSUM_TAG)
    for bit in range(0, len(good) * 8, 7):  # a bit in every byte, all eight bit positions
        flip_bit(path, bit)
        with pytest.raises(shards.DamagedShardError, match=path.name):
            shards.read_run_shard(path, series=False)
        assert not shards.is_complete_shard(path)
        path.write_bytes(good)
    for size in range(len(good)):
        path.write_bytes(good[:size])
        with pytest.raises(shards.DamagedShardError, match="damaged shard"):
            shards.shard_run_ids(path)
    path.write_bytes(good)
    assert [r["run_id"] for r in shards.read_run_shard(path)] == ["a", "b"]


def test_a_damaged_shard_is_reported_skipped_and_redone_on_resume(tmp_path: Path) -> None:
    with ResultsDir(tmp_path, SPEC) as store:
        bad = write_run_shard(tmp_path, store.generation,
                              [series_record("a"), series_record("b")])
        write_run_shard(tmp_path, store.generation, [series_record("c")])
    assert bad is not None
    before = finished_runs(tmp_path)
    flip_bit(bad, 8 * (len(bad.read_bytes()) // 2))
    # readers skip it, with one warning naming the file; its runs are not finished
    with pytest.warns(shards.DamagedShardWarning, match=bad.name) as caught:
        assert list(finished_runs(tmp_path, series=False)) == ["c"]
    assert len(caught) == 1
    assert "\n" not in str(caught[0].message)
    with pytest.warns(shards.DamagedShardWarning, match="not count as finished"):
        assert finished_ids(tmp_path) == {"c"}
    # an interrupted resume keeps the damaged file where it is
    store = ResultsDir(tmp_path, SPEC, resume=True)
    store.open()
    with pytest.warns(shards.DamagedShardWarning, match=bad.name):
        assert store.done() == {"c"}
    store.close(finished=False)
    assert bad.exists()
    # a resume that redoes its runs moves it aside when it finishes, never before
    with ResultsDir(tmp_path, SPEC, resume=True) as store:
        with pytest.warns(shards.DamagedShardWarning, match="moved"):
            assert store.done() == {"c"}
        store.write_runs([series_record("a"), series_record("b")])
        assert bad.exists()
    assert not bad.exists()
    assert (tmp_path / "damaged" / bad.name).is_file()
    after = finished_runs(tmp_path)
    assert {k: {f: v for f, v in r.items() if f != "generation"} for k, r in after.items()} == {
        k: {f: v for f, v in r.items() if f != "generation"} for k, r in before.items()}


def test_shards_written_before_the_checksums_read_unverified(tmp_path: Path) -> None:
    old = shards.shard_files(GOLDEN_SWEEP_DIR)
    assert old
    assert not any(shards.shard_is_verified(p) for p in old)
    assert all(shards.is_complete_shard(p) for p in old)
    # such a shard cut short is damaged, as is one whose arrays' CRC no longer matches
    import shutil

    copy = tmp_path / "sweep-dir"
    shutil.copytree(GOLDEN_SWEEP_DIR, copy)
    cut, flipped = shards.shard_files(copy)[:2]
    cut.write_bytes(cut.read_bytes()[:-30])
    import zipfile

    with zipfile.ZipFile(flipped) as archive:  # a bit inside the records' bytes
        info = archive.getinfo("records.npy")
        data = flipped.read_bytes()
        start = info.header_offset + 30 + int.from_bytes(data[info.header_offset + 26:
                                                              info.header_offset + 28], "little")
        start += int.from_bytes(data[info.header_offset + 28:info.header_offset + 30], "little")
    flip_bit(flipped, 8 * (start + info.file_size // 2))
    with pytest.warns(shards.DamagedShardWarning) as caught:
        ids = finished_ids(copy)
    assert sorted(str(w.message).split(":")[0] for w in caught) == sorted(
        [str(cut), str(flipped)])
    assert len(ids) == len(finished_ids(GOLDEN_SWEEP_DIR)) - shards.shard_count(
        cut.name) - shards.shard_count(flipped.name)


def test_results_on_a_damaged_directory_reports_and_skips(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    from uavqirl.cli.app import main

    def run_cli(argv: list[str]) -> tuple[int, str, str]:
        code = main(argv)
        out, err = capsys.readouterr()
        return code, out, err

    copy = tmp_path / "sweep-dir"
    shutil.copytree(GOLDEN_SWEEP_DIR, copy)
    code, out, err = run_cli(["results", str(copy), "--json"])
    assert code == 0
    whole = json.loads(out)
    victim = shards.shard_files(copy)[0]
    victim.write_bytes(b"")
    lost = set(shards.shard_run_ids(GOLDEN_SWEEP_DIR / "runs" / victim.name))
    code, out, err = run_cli(["results", str(copy), "--json"])
    assert code == 0
    assert [r for r in whole if r["run_id"] not in lost] == json.loads(out)
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"warning: DamagedShardWarning: {victim}: damaged shard (empty")
    assert "Traceback" not in err


@pytest.mark.parametrize(("name", "content", "needle"), [
    ("state.json", b"", "damaged (empty file); delete it and run again with --resume"),
    ("state.json", b'{"generation": "x"}', "generation = 'x'"),
    ("state.json", b"\xff\xfe", "not UTF-8"),
    ("spec.json", b'{"kind": "sweep", "finger', "damaged (not JSON: "),
    ("spec.json", b"[1]", "not a JSON object"),
])
def test_a_damaged_bookkeeping_file_is_named(tmp_path: Path, name: str, content: bytes,
                                             needle: str) -> None:
    with ResultsDir(tmp_path, SPEC) as store:
        write_run_file(tmp_path, store.generation, record("a"))
    (tmp_path / name).write_bytes(content)
    for resume in (True, False):
        with pytest.raises(StoreError) as info:
            ResultsDir(tmp_path, SPEC, resume=resume).open()
        message = str(info.value)
        assert message.startswith(f"{tmp_path / name}: damaged")
        assert needle in message
        assert "\n" not in message
    assert (tmp_path / name).read_bytes() == content  # left as it was
    if name == "state.json":  # what the message says to do works, and keeps the runs
        (tmp_path / name).unlink()
        with ResultsDir(tmp_path, SPEC, resume=True) as store:
            assert store.done() == {"a"}
