"""The test spine: markers by folder and the fixtures every kind of test shares.

Folders hold the kinds (``docs``: README "Tests"):

* ``tests/unit/``          in-process, no sockets or subprocesses: marker ``unit`` (``make test-fast``)
* ``tests/integration/``   the real service / CLI / Zenoh over real sockets on 127.0.0.1: ``integration``
* ``tests/hardening/``     fuzz and abuse campaigns against the real service: ``hardening``
* ``tests/support_tests/`` the tests of the test helpers in ``tests/support/``: ``support``
* ``tests/benchmarks/``    speed figures (``make bench``; not in the default run)

The marker is applied here from the folder, so a test file moved or added to a folder is marked
without touching it.  ``tests/`` is on ``sys.path`` (``pythonpath`` in pyproject.toml), so test
files import the helpers as ``from support.x import ...``.
"""

from __future__ import annotations

import gc
from pathlib import Path

import pytest

from support.paper import TWO_LAPS_US
from support.service import ServiceProc

TESTS = Path(__file__).resolve().parent
KIND_OF_FOLDER = {"unit": "unit", "integration": "integration", "hardening": "hardening",
                  "support_tests": "support", "benchmarks": "benchmark"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        try:
            folder = Path(item.fspath).resolve().relative_to(TESTS).parts[0]
        except ValueError:
            continue
        kind = KIND_OF_FOLDER.get(folder)
        if kind is not None:
            item.add_marker(getattr(pytest.mark, kind))


@pytest.fixture(autouse=True)
def _no_collector_pause_from_earlier_tests():
    """Each test starts with every object that earlier tests left alive moved out of the cyclic
    collector's reach (``gc.freeze``).  Late in a session this process holds ~2e5 such objects,
    and a full collection walked them all: pauses of 100-200 ms beside two burners (measured with
    a gc.callbacks probe over tests/hardening + test_mavlink_flight).  At --speedup 10 that is
    1-2 s of vehicle time with no fresh setpoint from the test, longer than COM_OF_LOSS_T, so
    the vehicle rightly re-anchored the stale setpoint and the circle test saw 0.5-2.2 m of
    error (the harness rule, README "Tests": the client must not starve).  Garbage the earlier
    tests left in cycles stays uncollected: memory, bounded by the session, not time."""
    gc.freeze()
    yield


@pytest.fixture(autouse=True)
def _a_setpoint_stream_ends_with_its_test(request):
    """A test that fails mid-flight leaves its setpoint streamer (support/setpoint_streamer.py)
    running; the module's next test on the same service would see OFFBOARD kept alive."""
    yield
    if "svc" in request.fixturenames:
        request.getfixturevalue("svc").client.stop_streaming()


@pytest.fixture(scope="session")
def paper_run():
    """The paper's scenario run headless once per session: two laps of the circle, 100 Hz rows."""
    from tiltrotor_sitl.core.sim import Simulation

    return Simulation().run(TWO_LAPS_US, 10_000)


@pytest.fixture(scope="module")
def svc(request, tmp_path_factory):
    """One real service for the whole test module (tests that do not interfere share it).

    The module says how to start it in a dict ``SERVICE`` of ``ServiceProc`` keywords plus
    ``args`` (extra command-line arguments), e.g. ``SERVICE = dict(speedup=20, profile="minimal")``.
    Started and up (first HEARTBEAT) before the first test; stopped after the last one, and also
    when it never comes up."""
    opts = dict(getattr(request.module, "SERVICE", {}))
    args = opts.pop("args", ())
    name = request.module.__name__.rsplit(".", 1)[-1]
    s = ServiceProc(tmp_path_factory.mktemp(name), *args, **opts).up()
    yield s
    s.close()


@pytest.fixture()
def vehicle():
    """A Zenoh vehicle (sink on a free loopback port, publishing a real Simulation) for logger tests."""
    from support.logger_harness import Vehicle

    v = Vehicle()
    yield v
    v.close()
