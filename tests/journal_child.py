"""Child process for the SIGKILL test: appends entries start..stop, acknowledging each.

Run as ``python -m tests.journal_child JOURNAL START STOP [torn|short]``; prints an entry's
index on stdout only after ``append`` returned, i.e. after the line was fsynced. Entries
alternate between a long and a short payload. With ``torn`` every line reaches the file in
two writes 20 ms apart, as a power cut or a kill in the middle of a large write leaves it: a
kill then tears lines for real. With ``short`` every payload is short, so the entry written
after a torn long line is shorter than the fragment it must replace.
"""

import os
import sys
import time
from pathlib import Path

from rig.journal import JournalWriter

SHORT = "x" * 20


def payload(i: int) -> str:
    """The payload of entry ``i``: long for even, short for odd indices."""
    return "x" * 300 if i % 2 == 0 else SHORT


_write = os.write


def _two_part_write(fd: int, data: bytes) -> int:
    half = len(data) // 2
    written = _write(fd, data[:half])
    time.sleep(0.02)
    return written + _write(fd, data[half:])


def main() -> None:
    path, start, stop = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    mode = sys.argv[4] if len(sys.argv) > 4 else ""
    if mode == "torn":
        os.write = _two_part_write  # the journal's one write per line now comes in two
    with JournalWriter(path, key=lambda e: e["i"]) as journal:
        for i in range(start, stop):
            journal.append({"i": i, "payload": SHORT if mode == "short" else payload(i),
                            "sq": i * i})
            sys.stdout.write(f"{i}\n")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
