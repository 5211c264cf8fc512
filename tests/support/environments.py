"""Race environments for worker processes that tests make fail on purpose (module level, so
spawned workers get them by reference)."""

from __future__ import annotations

import multiprocessing
import os

from metaplanner import app
from metaplanner.race.environment import RaceEnvironment

#: While a file exists at the path this variable names, a worker exits as it starts.
FAIL_MARKER_ENV = "METAPLANNER_TEST_WORKER_FAIL_MARKER"


def unless_marked(name_or_path: str) -> RaceEnvironment:
    """app.race_environment, except that a worker process exits (code 3) before it is ready
    while the marker file exists (the supervisor's own environment is loaded normally)."""
    marker = os.environ.get(FAIL_MARKER_ENV)
    if marker and os.path.exists(marker) and multiprocessing.parent_process() is not None:
        os._exit(3)
    return app.race_environment(name_or_path)
