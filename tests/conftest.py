"""Suite-wide test configuration (README, "Development": the tiers and how they run).

- Markers (pyproject.toml): `slow` for the runs whose length the physics or the real
  hardware's speed sets, and for the bulk of the matrices whose fast-tier cases prove the
  same thing once (the slow tier); `realtime` for the tests whose result depends on the
  host keeping pace with the wall clock (threaded emulators or firmware against a real or
  scaled clock, latencies measured in host time).
- tools/run-tests runs the realtime tests in a pass of their own, one at a time, after the
  others. With `PYTEST_REALTIME=grouped` they run under pytest-xdist (`--dist loadgroup`)
  as one group instead: one worker runs them one after the other, started first (the
  largest group), so they never compete with each other, only with the other worker.
- The other tests that share a module- or class-scoped fixture (a simulated run, a
  recording, a rendered film) go to one worker, so the fixture is built once; the rest
  are spread one by one.
"""

from __future__ import annotations

import os

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):  # one thread per worker: the workers share the cores
    import cv2

    cv2.setNumThreads(1)

SHARED_SCOPES = ("module", "class", "package")


def _group(item: pytest.Item) -> str | None:
    if item.get_closest_marker("realtime") is not None:
        return "realtime"
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    for name in info.names_closure:
        defs = info.name2fixturedefs.get(name)
        if defs and defs[-1].scope in SHARED_SCOPES:
            return item.nodeid.split("::")[0]
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not config.pluginmanager.hasplugin("xdist"):
        return  # a pass without xdist (-p no:xdist): no groups to form
    for item in items:
        group = _group(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
