"""Test budgets stretch with the machine's contention, and still catch a test that overruns."""

from __future__ import annotations

import os

import pytest

from tests.conftest import ROOT, contention

pytest_plugins = ["pytester"]

INNER = """
import tests.conftest
tests.conftest.contention = lambda: {load}
from tests.conftest import pytest_runtest_protocol  # noqa: F401
"""
SLOW = """
import time
import pytest

@pytest.mark.timeout(1)
def test_two_seconds_of_work():
    time.sleep(2)
"""


def test_contention_is_the_load_per_core_and_never_below_one(
        monkeypatch: pytest.MonkeyPatch) -> None:
    cores = os.cpu_count() or 1
    monkeypatch.setattr(os, "getloadavg", lambda: (8.0 * cores,) * 3)
    assert contention() >= 8.0  # the processes running right now can only add to it
    monkeypatch.setattr(os, "getloadavg", lambda: (0.0,) * 3)
    assert contention() >= 1.0


@pytest.mark.parametrize(("load", "passes"), [(1.0, False), (4.0, True)])
def test_a_one_second_budget_stretches_with_contention(pytester: pytest.Pytester,
                                                       monkeypatch: pytest.MonkeyPatch,
                                                       load: float, passes: bool) -> None:
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    pytester.makeconftest(INNER.format(load=load))
    pytester.makepyfile(SLOW)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-p", "no:xdist")
    result.assert_outcomes(passed=1 if passes else 0, failed=0 if passes else 1)
    if not passes:
        result.stdout.fnmatch_lines(["*Timeout (>1.0s)*"])
