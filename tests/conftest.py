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

from pathlib import Path

import pytest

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
