"""Fixtures shared by the test modules.

Markers: ``slow`` marks the end-to-end studies (the demo, the bench, the notebooks, training
runs, Ray clusters, interrupted sweeps); ``python -m pytest`` (the fast lane) leaves them out
and ``python -m pytest -m slow`` runs them (``.ci/run`` runs both).
"""

import pytest

from hybrid_drive.vehicle_params import VehicleParams


@pytest.fixture
def vehicle() -> VehicleParams:
    """The default car."""
    return VehicleParams()


@pytest.fixture(scope="session")
def unseen_frames(tmp_path_factory):
    """42 rendered frames of a seed no training used, every scene class and condition, no
    viewpoint augmentation: the data set the perception tests read."""
    from hybrid_drive.dataset import GenerateSettings, generate_dataset

    out = tmp_path_factory.mktemp("unseen") / "rvd"
    generate_dataset(out, GenerateSettings(frames=42, seed=777, augment_fraction=0.0),
                     progress=False)
    return out


@pytest.fixture
def drive():
    """``drive(controller, scenario, seed, faults="", **settings)``: the run's result on exact
    camera labels through the lane filter, built as ``hybrid-drive simulate`` builds it
    (``settings``: run-configuration keys with dots as double underscores, e.g.
    ``arbiter__emergency=False``)."""
    from hybrid_drive.config import RunConfig
    from hybrid_drive.runs import RunRequest, run_by_name

    def run(controller: str, scenario: str, seed: int, faults: str = "", **settings):
        config = RunConfig().with_values({k.replace("__", "."): v for k, v in settings.items()})
        request = RunRequest(scenario, controller, seed, "truth", "kf", faults, config)
        return run_by_name(request).result

    return run
