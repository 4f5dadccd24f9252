"""Child process for the SIGKILL test: appends entries start..stop, acknowledging each.

Run as ``python -m tests.journal_child JOURNAL START STOP``; prints an entry's index on stdout
only after ``append`` returned, i.e. after the line was fsynced.
"""

import sys
from pathlib import Path

from rig.journal import JournalWriter


def main() -> None:
    path, start, stop = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    payload = "x" * 300
    with JournalWriter(path, key=lambda e: e["i"]) as journal:
        for i in range(start, stop):
            journal.append({"i": i, "payload": payload, "sq": i * i})
            sys.stdout.write(f"{i}\n")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
