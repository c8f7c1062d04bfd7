"""Shared fixtures (paths to ../shared/data: tests needing it skip when it is absent) and the
markers, derived rather than listed: tests/<stage>/ mirrors bake/<stage>/, and every test is
marked with its stage folder (`-m writers`) and with each registered product its file is named
after (`-m specular`); `slow` marks the end-to-end tests `make test-fast` leaves out.

Tests import their twins both as `tests.reference...` and as `reference...`: both roots are put
on the path (tests/ is a package, so pytest itself only adds the project root)."""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
for _p in (ROOT, ROOT / "tests"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))
SHARED_DATA = Path(os.environ.get("BAKE_SHARED_DATA", ROOT.parent / "shared" / "data"))
# A `bake server` a developer has running must not serve the suite's `bake` processes (tests of
# the server itself set BAKE_SERVER for the processes they start: tests/cli/test_server.py).
os.environ.setdefault("BAKE_SERVER", "off")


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


TESTS = Path(__file__).resolve().parent
STAGES = sorted(p.name for p in TESTS.iterdir() if p.is_dir() and (p / "__init__.py").is_file() and p.name != "reference")


def _products():
    from bake.products import registry

    return sorted(registry())


def pytest_configure(config):
    for stage in STAGES:
        config.addinivalue_line("markers", f"{stage}: tests of bake/{stage}/ (tests/{stage}/)")
    for name in _products():
        config.addinivalue_line("markers", f"{name}: tests of the {name} product (file names naming it)")


def pytest_collection_modifyitems(config, items):
    products = _products()
    for item in items:
        path = Path(str(item.fspath)).resolve()
        rel = path.relative_to(TESTS).parts if TESTS in path.parents else ()
        if len(rel) > 1 and rel[0] in STAGES:
            item.add_marker(getattr(pytest.mark, rel[0]))
        stem = path.stem
        for name in products:
            if name in stem.split("_"):
                item.add_marker(getattr(pytest.mark, name))
