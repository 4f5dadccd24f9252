"""Test budgets stretch with the machine's contention, and still catch a test that overruns."""

from __future__ import annotations

import pytest

from tests.conftest import ROOT

pytest_plugins = ["pytester"]

INNER = """
import os
os.getloadavg = lambda: ({load} * (os.cpu_count() or 1),) * 3
from tests.conftest import pytest_runtest_protocol  # noqa: F401
"""
SLOW = """
import time
import pytest

@pytest.mark.timeout(1)
def test_two_seconds_of_work():
    time.sleep(2)
"""


@pytest.mark.parametrize(("load", "passes"), [(0.5, False), (4.0, True)])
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
