"""Suite-wide settings: under ``CI=true`` nothing is skipped silently.

A skip on a developer's machine says what is missing; on CI (``CI=true``, which ``.ci/run``
exports) every skipped test or module fails with its reason, so the run cannot pass with the
simulator or renderer tests left out.
"""

from __future__ import annotations

import pytest

from needs import on_ci

pytest_plugins = ["pytester"]


def _reason(longrepr) -> str:
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2])
    return str(longrepr)


def _fail_skip(report) -> None:
    report.outcome = "failed"
    report.longrepr = (f"skipped, and CI=true runs every test: {_reason(report.longrepr)} "
                       f"(install what is missing with `bash scripts/setup.sh`)")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if on_ci() and report.skipped and not hasattr(report, "wasxfail"):
        _fail_skip(report)


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    outcome = yield
    report = outcome.get_result()
    if on_ci() and report.skipped:
        _fail_skip(report)
