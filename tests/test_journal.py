"""The shot journal: durable appends, torn last lines, damage and duplicate detection."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.errors import JournalError
from rig.journal import JournalWriter, encode_line, scan
from tests.conftest import ROOT
from tests.journal_child import SHORT, payload


def key(entry: dict) -> int:
    return entry["i"]


def test_roundtrip(tmp_path: Path) -> None:
    path = tmp_path / "j.jsonl"
    with JournalWriter(path, key) as j:
        for i in range(5):
            j.append({"i": i, "v": [i, 2.5]})
    assert [e["i"] for e in scan(path, key).entries] == list(range(5))
    assert scan(path, key).entries[3] == {"i": 3, "v": [3, 2.5]}


@pytest.mark.parametrize("cut", [1, 10, -1])
def test_torn_last_line_is_ignored_and_cut_before_the_next_append(tmp_path: Path, cut: int) -> None:
    path = tmp_path / "j.jsonl"
    good = encode_line({"i": 0}) + encode_line({"i": 1})
    torn = encode_line({"i": 2})[:cut]
    path.write_bytes(good + torn)
    found = scan(path, key)
    assert [e["i"] for e in found.entries] == [0, 1]
    assert found.torn_bytes == len(torn)
    with JournalWriter(path, key) as j:
        j.append({"i": 2})
    assert path.read_bytes() == good + encode_line({"i": 2})


def test_damaged_interior_line_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "j.jsonl"
    lines = [encode_line({"i": i}) for i in range(3)]
    lines[1] = lines[1].replace(b'"i":1', b'"i":7')
    path.write_bytes(b"".join(lines))
    with pytest.raises(JournalError, match="line 2: damaged entry"):
        scan(path, key)


@pytest.mark.parametrize("fragment", [5, 400])
def test_a_damaged_complete_line_before_a_torn_fragment_is_an_error(tmp_path: Path,
                                                                     fragment: int) -> None:
    """The damaged line was taken for the torn tail (and cut away by the next writer) when a
    fragment followed it; the fragment is shorter, then longer, than the next entry."""
    path = tmp_path / "j.jsonl"
    damaged = encode_line({"i": 1}).replace(b'"i":1', b'"i":7')
    tail = (encode_line({"i": 2, "pad": "x" * 500}))[:fragment]
    path.write_bytes(encode_line({"i": 0}) + damaged + tail)
    before = path.read_bytes()
    with pytest.raises(JournalError, match="line 2: damaged entry"):
        scan(path, key)
    with pytest.raises(JournalError, match="line 2: damaged entry"):
        JournalWriter(path, key)
    assert path.read_bytes() == before


def test_a_damaged_last_line_with_nothing_after_it_is_a_torn_write(tmp_path: Path) -> None:
    path = tmp_path / "j.jsonl"
    damaged = encode_line({"i": 1}).replace(b'"i":1', b'"i":7')
    path.write_bytes(encode_line({"i": 0}) + damaged)
    found = scan(path, key)
    assert [e["i"] for e in found.entries] == [0] and found.torn_bytes == len(damaged)


def test_duplicate_entry_is_detected(tmp_path: Path) -> None:
    path = tmp_path / "j.jsonl"
    path.write_bytes(encode_line({"i": 0}) + encode_line({"i": 1}) + encode_line({"i": 0}))
    with pytest.raises(JournalError, match="line 3: duplicate entry for 0, first written on line"):
        scan(path, key)


def test_writer_refuses_a_second_entry_for_a_key(tmp_path: Path) -> None:
    path = tmp_path / "j.jsonl"
    with JournalWriter(path, key) as j:
        j.append({"i": 0})
        with pytest.raises(JournalError, match="refusing a second entry"):
            j.append({"i": 0, "other": True})
    assert len(scan(path, key).entries) == 1


def run_child(path: Path, start: int, stop: int, *mode: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "tests.journal_child", str(path), str(start), str(stop), *mode],
        stdout=subprocess.PIPE, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), text=True,
    )


def _size(path: Path) -> int:
    return path.stat().st_size if path.exists() else 0


def kill_while_writing(child: subprocess.Popen[str], path: Path, size: int,
                       delay_s: float) -> None:
    """SIGKILL ``child`` ``delay_s`` after it first grew ``path`` beyond ``size`` bytes: its
    start-up takes longer on a loaded machine, so the kill waits on its progress, not on a
    fixed sleep."""
    deadline = time.monotonic() + 60
    while _size(path) <= size and child.poll() is None:
        assert time.monotonic() < deadline, "the child wrote nothing in 60 s"
        time.sleep(0.002)
    time.sleep(delay_s)
    child.send_signal(signal.SIGKILL)


def test_sigkill_in_the_middle_of_a_line_tears_it_and_the_resume_cuts_it(
        tmp_path: Path) -> None:
    """Lines written in two parts, kills at random moments: some kills land between the
    parts (counted); the torn fragment is ignored, and the next run cuts it before it
    appends, also when what it appends is shorter than the fragment."""
    path = tmp_path / "j.jsonl"
    rng = random.Random(99)
    torn = 0
    acknowledged: set[int] = set()
    for kill in range(40):
        start = len(scan(path, key).entries)
        size = _size(path)
        child = run_child(path, start, 10**9, "torn")
        kill_while_writing(child, path, size, rng.uniform(0.0, 0.35))
        out, _ = child.communicate(timeout=60)
        acknowledged |= {int(x) for x in out.split()}
        found = scan(path, key)
        indices = [e["i"] for e in found.entries]
        assert indices == list(range(len(indices))) and acknowledged <= set(indices)
        torn += found.torn_bytes > 0
        n = len(indices)
        short = encode_line({"i": n, "payload": SHORT, "sq": n * n})
        if kill >= 15 and found.torn_bytes > len(short):
            break
    else:
        pytest.fail("no kill left a torn fragment longer than a short entry")
    assert torn >= 4, f"only {torn} kills tore a line"
    done = len(found.entries)
    child = run_child(path, done, done + 1, "short")  # one line, shorter than the fragment
    child.communicate(timeout=60)
    assert child.returncode == 0
    entries = scan(path, key).entries
    assert [e["i"] for e in entries] == list(range(done + 1))
    assert all(e["payload"] == (payload(e["i"]) if e["i"] < done else SHORT) for e in entries)
    assert path.read_bytes().endswith(b"\n") and scan(path, key).torn_bytes == 0


def test_sigkill_while_appending_never_loses_or_tears_an_entry(tmp_path: Path) -> None:
    """Kill the writer at random moments; acknowledged entries survive, resume appends cleanly."""
    path = tmp_path / "j.jsonl"
    rng = random.Random(1234)
    acknowledged: set[int] = set()
    for _ in range(20):
        start = len(scan(path, key).entries)
        size = _size(path)
        child = run_child(path, start, 10**9)
        kill_while_writing(child, path, size, rng.uniform(0.0, 0.2))
        out, _ = child.communicate(timeout=60)
        assert child.returncode == -signal.SIGKILL
        acknowledged |= {int(x) for x in out.split()}
        entries = scan(path, key).entries
        indices = [e["i"] for e in entries]
        assert indices == list(range(len(indices))), "entries must be a gap-free prefix"
        assert acknowledged <= set(indices), "an acknowledged entry was lost"
        assert all(e == {"i": e["i"], "payload": payload(e["i"]), "sq": e["i"] ** 2}
               for e in entries)
    done = len(scan(path, key).entries)
    assert done > 0
    child = run_child(path, done, done + 50)
    child.communicate(timeout=60)
    assert child.returncode == 0
    assert [e["i"] for e in scan(path, key).entries] == list(range(done + 50))
    assert path.read_bytes().endswith(b"\n")
