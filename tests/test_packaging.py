"""The package layout: light import, every subpackage importable, one registry."""

import importlib
import subprocess
import sys

import pytest

from hybrid_drive.controllers import SteeringController
from hybrid_drive.registry import controller_names, make_controller


def test_import_is_light():
    code = ("import sys, hybrid_drive, hybrid_drive.sim, hybrid_drive.controllers, "
            "hybrid_drive.config, hybrid_drive.registry; print(sorted(m for m in ('torch', "
            "'casadi', 'osqp', 'control', 'filterpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("name", ["hybrid_drive.models", "hybrid_drive.planners",
                                  "hybrid_drive.estimators", "hybrid_drive.sim",
                                  "hybrid_drive.analysis", "hybrid_drive.dataset",
                                  "hybrid_drive.envs"])
def test_subpackages_import(name):
    assert importlib.import_module(name).__doc__


def test_registry_builds_the_driver():
    assert "driver" in controller_names()
    controller = make_controller("driver")
    assert isinstance(controller, SteeringController) and controller.name == "driver"
