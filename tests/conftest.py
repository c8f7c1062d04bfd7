"""Shared fixtures: paths to ../shared/data (tests needing it skip when it is absent)."""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Tests import their twins both as `tests.reference...` and as `reference...`: put both roots on
# the path (tests/ is a package, so pytest itself only adds the project root).
for _p in (ROOT, ROOT / "tests"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))
SHARED_DATA = Path(os.environ.get("BAKE_SHARED_DATA", ROOT.parent / "shared" / "data"))


def shared(rel):
    """Path of a file in ../shared/data, or skip the test when it is not there."""
    p = SHARED_DATA / rel
    if not p.exists():
        pytest.skip(f"{p} not available")
    return p


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """With BAKE_REQUIRE_VALIDATORS=1 (CI), a skipped test of the independent readers is a failure:
    CI must never pass without them having checked the files."""
    outcome = yield
    report = outcome.get_result()
    if (os.environ.get("BAKE_REQUIRE_VALIDATORS") == "1" and report.skipped
            and Path(str(item.fspath)).name == "test_validators.py"):
        report.outcome = "failed"
        reason = report.longrepr[-1] if isinstance(report.longrepr, tuple) else report.longrepr
        report.longrepr = f"skipped in CI (BAKE_REQUIRE_VALIDATORS=1), which counts as a failure: {reason}"
