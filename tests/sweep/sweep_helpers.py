"""Run functions for the sweep tests (a module, so spawned workers and Ray can import it)."""

import dataclasses
import os
from pathlib import Path

from hybrid_drive.sweep.execute import execute_run


def failing_on_seed_1(task):
    """The real run, but seed 1 asks for a controller that does not exist: the run raises."""
    if task.request.seed == 1:
        task = dataclasses.replace(
            task, request=dataclasses.replace(task.request, controller="no-such-controller"))
    return execute_run(task)


def dying_once(task):
    """Kill this worker (no clean-up, like SIGKILL) the first time run 2 starts; then the
    real run. The marker file is named by HYBRID_DRIVE_TEST_MARKER."""
    marker = Path(os.environ["HYBRID_DRIVE_TEST_MARKER"])
    if task.index == 2 and not marker.exists():
        marker.touch()
        os._exit(9)
    return execute_run(task)
