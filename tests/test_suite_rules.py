"""The suite's own rules: on CI (``CI=true``) a skip is a failure that names what is missing."""

from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).parent

SKIPPING = '''
import pytest
from needs import need

need("no_such_simulator_module", "the 3D tests need it")

def test_never_runs():
    assert False
'''

SKIP_IN_TEST = '''
import pytest

def test_renderer():
    pytest.skip("no Vulkan driver")

def test_fine():
    pass
'''


@pytest.fixture
def suite(pytester):
    pytester.makeconftest((HERE / "conftest.py").read_text().replace('pytest_plugins = ["pytester"]', ""))
    pytester.makepyfile(needs=(HERE / "needs.py").read_text())
    pytester.makepyfile(test_missing_sim=SKIPPING, test_renderer=SKIP_IN_TEST)
    return pytester


@pytest.mark.parametrize("ci", ["true", "1"])
def test_on_ci_a_missing_simulator_or_renderer_fails_the_run(suite, monkeypatch, ci):
    monkeypatch.setenv("CI", ci)
    res = suite.runpytest_subprocess("-p", "no:cacheprovider")
    assert res.ret != 0  # the module that cannot import its simulator stops the run
    out = res.stdout.str()
    assert "no_such_simulator_module cannot be imported" in out and "CI=true" in out
    res = suite.runpytest_subprocess("-p", "no:cacheprovider", "test_renderer.py")
    assert res.ret != 0
    res.assert_outcomes(passed=1, failed=1)
    assert "no Vulkan driver" in res.stdout.str() and "CI=true runs every test" in res.stdout.str()


def test_elsewhere_they_are_skipped_with_the_reason(suite, monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    res = suite.runpytest_subprocess("-p", "no:cacheprovider", "-rs")
    assert res.ret == 0
    res.assert_outcomes(passed=1, skipped=2)
    assert "no_such_simulator_module cannot be imported" in res.stdout.str()
