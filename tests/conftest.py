"""Shared test fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def contention() -> float:
    """How many times longer than on an idle machine a CPU-bound test takes now: runnable
    processes per core, the larger of the one-minute load average and the count running at
    this moment (the average lags a minute behind a load that has just begun), at least 1."""
    try:
        load = os.getloadavg()[0]
    except OSError:  # no load average on this platform
        return 1.0
    try:
        running = float(Path("/proc/loadavg").read_text().split()[3].split("/")[0])
    except (OSError, IndexError, ValueError):
        running = 0.0
    return max(1.0, max(load, running) / (os.cpu_count() or 1))


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):
    """Each test's timeout (its own mark, else --timeout, else the ini's) is a budget of work:
    on a machine shared with other heavy work it is stretched by the contention, so that a
    test fails for hanging, not for sharing its cores."""
    marker = item.get_closest_marker("timeout")
    budget = (marker.args[0] if marker is not None and marker.args else
              marker.kwargs.get("timeout") if marker is not None else None)
    if budget is None:
        budget = item.config.getoption("timeout", None) or item.config.getini("timeout")
    if budget and float(budget) > 0:
        item.add_marker(pytest.mark.timeout(float(budget) * contention()), append=False)
    yield


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]):
    """Run the lumirig CLI in-process; returns (exit code, stdout, stderr)."""
    from rig.cli.main import main

    def run(*args: str) -> tuple[int, str, str]:
        code = main(list(args))
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run
