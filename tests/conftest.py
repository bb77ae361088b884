"""Suite-wide rule: where ``VIBRO_NO_SKIPS=1`` (set by .ci/run), a skipped test fails.

A fresh machine without OpenCL (or without the study extra) skips the tests that need it, each with
its reason. CI installs PoCL and every extra, so there a skip can only mean a broken install: the
report turns it into a failure, except the skips of :data:`ALLOWED_SKIPS` (CI has no CUDA device).
"""

import os

import pytest

#: Substrings of the skip reasons that CI accepts.
ALLOWED_SKIPS = ("CUDA",)


def _skip_reason(report):
    longrepr = report.longrepr
    return longrepr[2] if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if os.environ.get("VIBRO_NO_SKIPS") == "1" and report.skipped and not hasattr(report, "wasxfail"):
        reason = _skip_reason(report)
        if not any(allowed in reason for allowed in ALLOWED_SKIPS):
            report.outcome = "failed"
            report.longrepr = f"skipped where VIBRO_NO_SKIPS=1 (CI): {reason}"
