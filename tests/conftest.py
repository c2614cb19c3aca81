"""Suite-wide test configuration (README, "Development": the tiers and how they run).

- Markers (pyproject.toml): `slow` for the runs whose length the physics or the real
  hardware's speed sets (the slow tier); `realtime` for the tests whose result depends on
  the host keeping pace with the wall clock (threaded emulators or firmware against a real
  or scaled clock, latencies measured in host time). tools/run-tests runs the realtime
  tests in a pass of their own, one at a time, after the parallel pass of the others.
- Under pytest-xdist the tests that share a module- or class-scoped fixture (a simulated
  run, a recording, a rendered film) go to one worker (`--dist loadgroup`), so the
  fixture is built once; the other tests are spread one by one.
"""

from __future__ import annotations

import pytest

SHARED_SCOPES = ("module", "class", "package")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not config.pluginmanager.hasplugin("xdist"):
        return  # the serial pass (-p no:xdist): no groups to form
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        for name in info.names_closure:
            defs = info.name2fixturedefs.get(name)
            if defs and defs[-1].scope in SHARED_SCOPES:
                item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
                break
