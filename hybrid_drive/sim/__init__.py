"""The closed-loop simulator: road, vehicle, obstacles, perception modes, cameras and renderer,
driver model, scenarios.

Stands in for the car and for the paper's data set (sec. V-B, "internal controller, vehicle model
and road circumstance").
"""

from .driver import DriverModel, DriverParams, sample_driver
from .labels import LabelSettings, exact_labels, free_space_masks
from .obstacles import Obstacle, ObstacleSpec
from .perception import (NoiseModel, NoisyPerception, Perception, StatePerception,
                         TruthPerception)
from .render import Renderer
from .road import Road, RoadSpec, Segment
from .scenario import BUILTIN_SCENARIOS, NavEvent, Scenario, ScenarioError, load_scenario
from .scene import Scene, SceneVehicle
from .scenery import CONDITIONS, SCENE_CLASSES, Scenery, make_scenery
from .simulator import (LOG_COLUMNS, ClosedLoop, LaneChange, RunResult, SimSettings, TickRecord,
                        simulate)
from .vehicle import VEHICLE_MODELS, Vehicle, VehicleParams

__all__ = ["BUILTIN_SCENARIOS", "CONDITIONS", "ClosedLoop", "DriverModel", "DriverParams",
           "LOG_COLUMNS", "LabelSettings", "LaneChange", "NavEvent", "NoiseModel",
           "NoisyPerception", "Obstacle", "ObstacleSpec", "Perception", "Renderer", "Road",
           "RoadSpec",
           "RunResult", "SCENE_CLASSES", "Scenario", "ScenarioError", "Scene", "SceneVehicle",
           "Scenery", "Segment", "SimSettings", "StatePerception", "TickRecord", "TruthPerception",
           "VEHICLE_MODELS", "Vehicle", "VehicleParams", "exact_labels", "free_space_masks",
           "load_scenario", "make_scenery", "sample_driver", "simulate"]
