"""The closed-loop simulator: road, vehicle, obstacles, truth perception, driver model, scenarios.

Stands in for the car and for the paper's data set (sec. V-B, "internal controller, vehicle model
and road circumstance").
"""

from .driver import DriverModel, DriverParams, sample_driver
from .obstacles import Obstacle, ObstacleSpec
from .road import Road, RoadSpec, Segment
from .scenario import BUILTIN_SCENARIOS, NavEvent, Scenario, ScenarioError, load_scenario
from .simulator import LOG_COLUMNS, LaneChange, RunResult, SimSettings, simulate
from .vehicle import VEHICLE_MODELS, Vehicle, VehicleParams

__all__ = ["BUILTIN_SCENARIOS", "DriverModel", "DriverParams", "LOG_COLUMNS", "LaneChange",
           "NavEvent", "Obstacle", "ObstacleSpec", "Road", "RoadSpec", "RunResult", "Scenario",
           "ScenarioError", "Segment", "SimSettings", "VEHICLE_MODELS", "Vehicle",
           "VehicleParams", "load_scenario", "sample_driver", "simulate"]
