"""On a failing system test, the tail of the `lostcargo up` log goes into the report."""

from __future__ import annotations

import pytest


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if rep.when == "call" and rep.failed and "system" in getattr(item, "funcargs", {}):
        procs = item.funcargs["system"][2]
        rep.sections.append(("lostcargo up log (last 6000 characters)", procs.log("up")[-6000:]))
