"""How long each stage of a session took when it last did its work.

A rerun finds most stages up to date and skips them in seconds; reporting those seconds as the
stage's time (as the demo's report did: capture 13.2 s, total 15 s for a session that took 15
minutes) says nothing. ``stage_times.json`` in the session folder keeps, per stage, the seconds
of the run that did the work, when, and the peak memory it took; a skipped stage keeps them and
is marked up to date. The peak is this process's resident high-water mark over the stage
(Linux's ``VmHWM``, reset between stages through ``/proc/self/clear_refs`` where the kernel
honours it; elsewhere the process's peak so far); child processes (a reprocessing's Dask
workers) are not in it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rig.atomic import write_atomic

FILE = "stage_times.json"


def _status_kb() -> dict[str, int]:
    """``VmHWM`` and ``VmRSS`` (kB) from one read of ``/proc/self/status``; empty elsewhere."""
    try:
        lines = Path("/proc/self/status").read_text().splitlines()
    except OSError:
        return {}
    out = {}
    for line in lines:
        key, _, value = line.partition(":")
        if key in ("VmHWM", "VmRSS") and value.split():
            out[key] = int(value.split()[0])
    return out


def peak_memory_mb() -> float:
    """This process's peak resident memory (MB) since it started or since
    :func:`reset_peak_memory`."""
    status = _status_kb()
    if "VmHWM" in status:
        return status["VmHWM"] / 1024
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux


def reset_peak_memory() -> bool:
    """Start the peak afresh from the memory in use now; False where the system cannot.

    Some kernels (sandboxes among them) accept the write to ``clear_refs`` and keep the
    high-water mark, so the reset counts only when the mark has come down to the memory in use.
    """
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    status = _status_kb()
    return "VmHWM" in status and "VmRSS" in status and status["VmHWM"] <= status["VmRSS"] + 1024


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
        """Note that ``stage`` took ``seconds`` now, and the peak memory since the stage
        before it; it did its work or was up to date. The record is written at once: a run
        that dies in a later stage keeps the times of the stages it finished."""
        peak = peak_memory_mb()
        reset_peak_memory()
        self.this_run[stage] = seconds
        if did_work or stage not in self.stages:
            self.stages[stage] = {"seconds": seconds, "peak_memory_mb": round(peak, 1),
                                  "ran": datetime.now(UTC).isoformat(timespec="seconds")}
        if not did_work:
            self.skipped.append(stage)
        self.save()

    def save(self) -> None:
        """Write the record atomically."""
        write_atomic(self.path, json.dumps({"format_version": 1, "stages": self.stages},
                                           indent=1).encode() + b"\n")

    def metrics(self) -> dict[str, Any]:
        """``timings_s`` (each stage's seconds when it did its work, and their total),
        ``peak_memory_mb`` (each stage's peak then, and the largest; None for a record
        written before peaks were kept), ``timings_this_run_s`` and ``stages_up_to_date``
        for ``metrics.json``."""
        work = {k: float(self.stages[k]["seconds"]) for k in self.this_run}
        peaks = {k: self.stages[k].get("peak_memory_mb") for k in self.this_run}
        known = [v for v in peaks.values() if v is not None]
        return {"timings_s": {**work, "total": sum(work.values())},
                "peak_memory_mb": {**peaks, "max": max(known) if known else None},
                "timings_this_run_s": {**self.this_run, "total": sum(self.this_run.values())},
                "stages_up_to_date": list(self.skipped)}

    def rows(self) -> list[list[str]]:
        """Report rows: stage, seconds of its work, its peak memory then (MB), when it ran,
        seconds this run."""
        out = []
        for k, now in self.this_run.items():
            entry = self.stages[k]
            when = "this run" if k not in self.skipped else f"up to date (ran {entry['ran']})"
            peak = entry.get("peak_memory_mb")
            out.append([k, f"{entry['seconds']:.1f}", "-" if peak is None else f"{peak:.0f}",
                        when, f"{now:.1f}"])
        metrics = self.metrics()
        peak = metrics["peak_memory_mb"]["max"]
        out.append(["total", f"{metrics['timings_s']['total']:.1f}",
                    "-" if peak is None else f"{peak:.0f}", "",
                    f"{metrics['timings_this_run_s']['total']:.1f}"])
        return out
