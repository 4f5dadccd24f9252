"""How long each stage of a session took when it last did its work.

A rerun finds most stages up to date and skips them in seconds; reporting those seconds as the
stage's time (as the demo's report did: capture 13.2 s, total 15 s for a session that took 15
minutes) says nothing. ``stage_times.json`` in the session folder keeps, per stage, the seconds
of the run that did the work and when; a skipped stage keeps them and is marked up to date.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rig.atomic import write_atomic

FILE = "stage_times.json"


@dataclass
class StageTimes:
    """Per stage ``{"seconds", "ran"}`` of the run that did its work, and what this run did
    (``this_run``: seconds per stage, ``skipped``: the stages found up to date)."""

    path: Path
    stages: dict[str, dict[str, Any]] = field(default_factory=dict)
    this_run: dict[str, float] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)

    @classmethod
    def load(cls, folder: Path) -> StageTimes:
        """The record in ``folder`` (empty if none or unreadable: it is only a record)."""
        path = Path(folder) / FILE
        try:
            data = json.loads(path.read_text())
            stages = {k: v for k, v in data["stages"].items()
                      if isinstance(v, dict) and isinstance(v.get("seconds"), int | float)}
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            stages = {}
        return cls(path, stages)

    def record(self, stage: str, seconds: float, did_work: bool) -> None:
        """Note that ``stage`` took ``seconds`` now; it did its work or was up to date."""
        self.this_run[stage] = seconds
        if did_work or stage not in self.stages:
            self.stages[stage] = {"seconds": seconds,
                                  "ran": datetime.now(UTC).isoformat(timespec="seconds")}
        if not did_work:
            self.skipped.append(stage)

    def save(self) -> None:
        """Write the record atomically."""
        write_atomic(self.path, json.dumps({"format_version": 1, "stages": self.stages},
                                           indent=1).encode() + b"\n")

    def metrics(self) -> dict[str, Any]:
        """``timings_s`` (each stage's seconds when it did its work, and their total),
        ``timings_this_run_s`` and ``stages_up_to_date`` for ``metrics.json``."""
        work = {k: float(self.stages[k]["seconds"]) for k in self.this_run}
        return {"timings_s": {**work, "total": sum(work.values())},
                "timings_this_run_s": {**self.this_run, "total": sum(self.this_run.values())},
                "stages_up_to_date": list(self.skipped)}

    def rows(self) -> list[list[str]]:
        """Report rows: stage, seconds of its work, when it ran, seconds this run."""
        out = []
        for k, now in self.this_run.items():
            entry = self.stages[k]
            when = "this run" if k not in self.skipped else f"up to date (ran {entry['ran']})"
            out.append([k, f"{entry['seconds']:.1f}", when, f"{now:.1f}"])
        work = sum(float(self.stages[k]["seconds"]) for k in self.this_run)
        out.append(["total", f"{work:.1f}", "", f"{sum(self.this_run.values()):.1f}"])
        return out
