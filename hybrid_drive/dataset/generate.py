"""``hybrid-drive dataset generate``: an RVD-like data set from simulated drives (sec. IV-B).

Frames are shared out evenly over every (scene class, condition) pair asked for. Each pair gets
drives of its own, each at most ``drive_s`` long (so that a larger data set holds more drives,
not longer ones, and obstacles and lane changes do not thin out per frame): a random road of
that class (lanes, width, a curve or not), a sampled human-like driver
(:func:`~hybrid_drive.sim.driver.sample_driver`) in closed loop with truth perception, other
traffic and stopped cars that appear ahead (so the drives hold the paper's lane changes and
obstacles), and navigation commands. Every ``frame_interval_s`` the three views
are rendered and stored with the exact labels, free-space masks, vehicle states, the driver's
actions (steering-wheel angle; accelerator and brake as the speed law's acceleration over its
limits) and the cognitive map the driver saw. ``augment_fraction`` of the frames are recovery
views (sec. IV-B, V-A-1): the car displaced sideways and yawed, each view synthesised from the
nearest camera by viewpoint transformation, its labels and masks transformed with the same
homography; their actions are NaN (what the driver would do from that pose was not recorded).

Perturbed poses: ``perturb_fraction`` of the recorded frames are rendered with the car moved
to a random lateral position anywhere on the road (across the lane lines, as in a lane
change) and yawed by up to ``perturb_yaw_rad``, with the exact labels of that pose (the
renderer knows the scene, so nothing is warped); their actions are NaN too.

Closed-loop mode (DAgger, Ross, Gordon & Bagnell 2011): with ``loop_controllers`` the drives
are driven by those controllers (round robin) on ``--perception cnn`` with the lane filter,
the network of ``loop_weights`` reading the rendered cameras, so the frames come from the
states the loop with that network visits (its drifts, late lane changes and recoveries); every
recorded frame is stored with the exact labels of the scene, not with what the network read.
With ``loop_plants`` the drives also take turns on those plants: a car on tyres drives with
side slip and yaws differently in a lane change, so its cameras see poses the kinematic
bicycle never visits. Each row's ``plant`` column says which car drove it.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from .. import __version__
from .._checks import require_each_of, require_int_at_least, require_positive
from ..augment import (displaced_camera, nearest_camera, transform_labels, viewpoint_homography,
                       viewpoint_transform)
from ..camera import VIEWS, CameraRig
from ..geometry import LABEL_NAMES
from ..types import SPEED, STEER, X, Y, YAW, YAW_RATE, NavCommand
from .format import FORMAT_NAME, FORMAT_VERSION, MAP_COLUMNS

#: Size of a drive's first stretch that is not recorded (the car settles) [s].
_WARMUP_S = 2.0


@dataclass(frozen=True)
class GenerateSettings:
    """Settings of :func:`generate_dataset` (saved in ``meta.json``).

    Attributes
    ----------
    frames : int
        Number of frames (rows), recovery views included, >= 1.
    seed : int
        Seed of everything: roads, drivers, scenery, rendering.
    scene_classes : tuple of str
        Scene classes to cover (:data:`~hybrid_drive.sim.scenery.SCENE_CLASSES`).
    conditions : tuple of str
        Conditions to cover (:data:`~hybrid_drive.sim.scenery.CONDITIONS`).
    augment_fraction : float
        Share of the frames that are recovery views, in [0, 0.9].
    max_lateral_m : float
        Largest sideways displacement of a recovery view [m].
    max_yaw_rad : float
        Largest yaw of a recovery view [rad].
    frame_interval_s : float
        Time between recorded frames of a drive [s].
    drive_s : float
        Longest recorded stretch of one drive [s]; a pair's frames come from as many drives as
        that takes.
    perturb_fraction : float
        Share of the recorded frames rendered at a perturbed pose, in [0, 1].
    perturb_yaw_rad : float
        Largest yaw of a perturbed pose [rad].
    loop_controllers : tuple of str
        Closed-loop mode: the registered controllers that drive (empty: the sampled driver
        model on exact labels).
    loop_weights : str, optional
        Closed-loop mode: the perception weights in the loop (None: the committed ones).
    loop_plants : tuple of str
        Closed-loop mode: the simulated car of the drives, in turn, each one of
        :data:`~hybrid_drive.sim.vehicle.VEHICLE_MODELS` (empty: the drive's own, the
        kinematic bicycle). With three controllers and two plants, six drives cover every
        pair.
    """

    frames: int
    seed: int = 0
    scene_classes: tuple = ("highway", "moderate_urban", "heavy_urban")
    conditions: tuple = ("clear", "illumination", "cloudy", "rain", "snow", "night", "fog")
    augment_fraction: float = 0.2
    max_lateral_m: float = 1.0
    max_yaw_rad: float = 0.12
    frame_interval_s: float = 0.5
    drive_s: float = 30.0
    perturb_fraction: float = 0.0
    perturb_yaw_rad: float = 0.15
    loop_controllers: tuple = ()
    loop_weights: str | None = None
    loop_plants: tuple = ()
    rig: CameraRig = field(default_factory=CameraRig)

    def __post_init__(self) -> None:
        from ..sim.scenery import CONDITIONS, SCENE_CLASSES

        if not (isinstance(self.frames, int) and 1 <= self.frames <= 10_000_000):
            raise ValueError(f"frames must be an integer >= 1, got {self.frames!r}")
        require_int_at_least(self, ("seed",), 0)
        for name, allowed in (("scene_classes", SCENE_CLASSES), ("conditions", CONDITIONS)):
            values = getattr(self, name)
            if not values:
                raise ValueError(f"{name} must name at least one of {allowed}")
            require_each_of(values, allowed, name[:-1].replace("_", " "))
        if not (math.isfinite(self.augment_fraction) and 0 <= self.augment_fraction <= 0.9):
            raise ValueError(f"augment_fraction must be in [0, 0.9], got "
                             f"{self.augment_fraction!r}")
        require_positive(self, ("max_lateral_m", "max_yaw_rad", "frame_interval_s", "drive_s",
                                "perturb_yaw_rad"), "")
        if not (math.isfinite(self.perturb_fraction) and 0 <= self.perturb_fraction <= 1):
            raise ValueError(f"perturb_fraction must be in [0, 1], got "
                             f"{self.perturb_fraction!r}")
        if self.loop_controllers:
            from ..registry import controller_names

            require_each_of(self.loop_controllers, controller_names(), "loop controller")
        if self.loop_plants:
            from ..sim.vehicle import VEHICLE_MODELS

            if not self.loop_controllers:
                raise ValueError("loop_plants needs loop_controllers (closed-loop mode)")
            require_each_of(self.loop_plants, VEHICLE_MODELS, "loop plant")


def _drive(scene_class: str, rng: np.random.Generator, seconds: float):
    """A random scenario of ``scene_class`` that lasts at least ``seconds`` of driving.

    Slower traffic in any lane (a quarter of it trucks of 10-18 m), half the time a stopped
    car revealed ahead in the car's lane, and in a third of the drives a stopped block of
    15-60 m in a lane beside the car's (road works, the cone lines of a lane-change course):
    the car drives past its flank, which a side camera sees with the contact row clipped to
    the visible ground for the block's whole length (an obstacle beside the car must not
    vanish from the map while the car is next to it).
    """
    from ..sim import NavEvent, ObstacleSpec, RoadSpec, Scenario, Segment

    highway = scene_class == "highway"
    lanes = int(rng.integers(2, 5)) if highway else int(rng.integers(2, 4))
    width = float(rng.uniform(3.5, 3.75) if highway else rng.uniform(3.0, 3.5))
    speed = float(rng.uniform(15.0, 22.0) if highway else rng.uniform(8.0, 14.0))
    duration = seconds + _WARMUP_S + 5.0
    length = speed * duration + 250.0
    segments = [Segment("straight", 40.0)]
    if rng.random() < 0.6:
        radius = float(rng.uniform(300.0, 1000.0) if highway else rng.uniform(150.0, 500.0))
        segments += [Segment("clothoid", 40.0),
                     Segment("arc", length, float(rng.choice([-1.0, 1.0])) / radius)]
    else:
        segments.append(Segment("straight", length))
    start_lane = int(rng.integers(0, lanes))
    obstacles = []
    traffic = {"highway": 1, "moderate_urban": 2, "heavy_urban": 4}[scene_class]
    for _ in range(int(rng.integers(0, traffic + 1))):
        length = float(rng.uniform(10.0, 18.0) if rng.random() < 0.25 else rng.uniform(4.0, 5.0))
        obstacles.append(ObstacleSpec(lane=int(rng.integers(0, lanes)),
                                      distance_m=float(rng.uniform(25.0, 120.0)) + length,
                                      speed_mps=float(speed * rng.uniform(0.7, 0.95)),
                                      length_m=length))
    if rng.random() < 0.35:  # a stopped block beside the car's lane, passed along its length
        beside = [lane for lane in (start_lane - 1, start_lane + 1) if 0 <= lane < lanes]
        length = float(rng.uniform(15.0, 60.0))
        obstacles.append(ObstacleSpec(lane=int(rng.choice(beside)),
                                      distance_m=float(rng.uniform(20.0, 100.0)) + length,
                                      length_m=length))
    if rng.random() < 0.5:
        t0 = float(rng.uniform(0.0, max(seconds - 4.0, 0.5)))
        obstacles.append(ObstacleSpec(lane=start_lane, distance_m=float(rng.uniform(60.0, 150.0)),
                                      reveal_time_s=(t0, t0 + 2.0)))
    navigation = ()
    if rng.random() < 0.5:
        command = NavCommand.LEFT if start_lane < lanes - 1 else NavCommand.RIGHT
        navigation = (NavEvent(command, float(rng.uniform(_WARMUP_S, _WARMUP_S + seconds))),)
    return Scenario(name=f"{scene_class}-drive", road=RoadSpec(lanes, width, tuple(segments)),
                    desired_speed_mps=speed, duration_s=duration, start_lane=start_lane,
                    start_s_m=10.0, obstacles=tuple(obstacles), navigation=navigation)


def generate_dataset(out: Path, settings: GenerateSettings, progress: bool = True) -> int:
    """Write a data set to ``out`` (which must not exist or be an empty folder).

    Everything is written into a temporary folder beside ``out`` and moved into place at the
    end, so an interrupted run leaves nothing half written.

    Returns
    -------
    int
        Number of frames written.
    """
    from tqdm import tqdm

    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise FileExistsError(f"--out {out} exists and is not an empty folder; nothing is "
                              f"overwritten")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        (tmp / "images").mkdir()
        (tmp / "masks").mkdir()
        with tqdm(total=settings.frames, desc="frames", unit="frame", disable=not progress) as bar:
            rows = _generate(tmp, settings, bar)
        _write_table(rows, tmp / "frames.parquet")
        meta = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "frames": len(rows),
                "package_version": __version__, "calibration": settings.rig.to_dict(),
                "settings": {k: v for k, v in asdict(settings).items() if k != "rig"}}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
        if out.exists():
            out.rmdir()
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return len(rows)


def _plan(settings: GenerateSettings) -> list[tuple[str, str, int]]:
    """(scene class, condition, real frames) for every pair, frames shared out evenly."""
    pairs = [(c, k) for c in settings.scene_classes for k in settings.conditions]
    n_aug = int(round(settings.frames * settings.augment_fraction))
    n_real = max(settings.frames - n_aug, 1)
    base, extra = divmod(n_real, len(pairs))
    return [(c, k, base + (i < extra)) for i, (c, k) in enumerate(pairs)]


def _generate(tmp: Path, settings: GenerateSettings, bar) -> list[dict]:
    from ..sim import SimSettings, simulate
    from ..sim.labels import exact_labels, free_space_masks
    from ..sim.render import Renderer
    from ..sim.scenery import make_scenery

    rig = settings.rig
    sim_settings = SimSettings()
    vp = sim_settings.vehicle
    stride = int(round(settings.frame_interval_s / sim_settings.control_dt_s))
    warm = int(round(_WARMUP_S / sim_settings.control_dt_s))
    seq = np.random.SeedSequence(settings.seed)
    rows: list[dict] = []
    plan = _plan(settings)
    n_aug = settings.frames - sum(n for _, _, n in plan)
    per_drive = max(int(settings.drive_s / settings.frame_interval_s), 1)
    for (scene_class, condition, wanted), child in zip(plan, seq.spawn(len(plan))):
        rng = np.random.default_rng(child)
        got = 0
        # a drive cut short (a collision) is topped up by another, up to 20 times
        for _attempt in range(-(-wanted // per_drive) + 20):
            if got >= wanted:
                break
            records: list = []
            ticks = [0]

            def observe(record, records=records, ticks=ticks):
                if ticks[0] >= warm and (ticks[0] - warm) % stride == 0:
                    records.append(record)
                ticks[0] += 1

            scenario = _drive(scene_class, rng,
                              min(wanted - got, per_drive) * settings.frame_interval_s)
            sequence = len({r["sequence"] for r in rows})
            driver, perception, estimator, drive_settings = _driving(
                settings, scene_class, condition, rng, sim_settings, sequence)
            plant = drive_settings.plant.model or scenario.vehicle_model
            result = simulate(scenario, driver, seed=int(rng.integers(2**31)),
                              settings=drive_settings, perception=perception,
                              estimator=estimator, observer=observe)
            road = result.road
            if settings.loop_controllers:  # the scenery the network saw
                render = perception.render
            else:
                renderer = Renderer(rig, make_scenery(road, scene_class, condition, rng,
                                                      traffic=False))

                def render(scene, renderer=renderer):
                    return renderer.render(scene, rng)
            for record in records[:min(wanted - got, per_drive)]:
                frame = len(rows)
                lateral = yaw = 0.0
                if settings.perturb_fraction > 0 and rng.random() < settings.perturb_fraction:
                    record, lateral, yaw = _perturbed(record, rng, settings.perturb_yaw_rad)
                images = render(record.scene)
                percept = exact_labels(record.scene, rig)
                masks = free_space_masks(record.scene, rig)
                row = _row(frame, sequence, scene_class, condition, record, percept, road, vp)
                row["plant"] = plant
                if lateral or yaw:
                    row.update(augmented=True, augment_lateral_m=lateral, augment_yaw_rad=yaw,
                               steering_wheel=math.nan, accelerator=math.nan, brake=math.nan)
                    for name in MAP_COLUMNS[:6]:
                        row[name] -= lateral
                _write_frame(tmp, row, images, masks)
                rows.append(row)
                got += 1
                bar.update(1)
    _augment(tmp, rows, n_aug, rig, settings, np.random.default_rng(seq.spawn(1)[0]), bar)
    return rows


def _driving(settings: GenerateSettings, scene_class: str, condition: str,
             rng: np.random.Generator, sim_settings, drive: int):
    """The controller, perception, filter and simulation settings of a drive: a sampled
    driver on exact labels, or (closed-loop mode) the next loop controller on the network's
    reading, on the next loop plant."""
    from ..sim.driver import DriverModel, sample_driver
    from ..sim.perception import TruthPerception

    vp = sim_settings.vehicle
    if not settings.loop_controllers:
        # no yaw-gain adaptation (wheelbase_m): these drives are on the kinematic plant,
        # where it changes nothing, and the committed perception weights came from them
        return DriverModel(vp.max_steer_rad, sample_driver(rng)), TruthPerception(
            settings.rig), None, sim_settings
    from ..config import RunConfig
    from ..models.cnn_perception import CNNPerception
    from ..models.settings import PerceptionSettings
    from ..registry import ControllerContext, make_controller
    from ..runs import make_estimator

    if settings.loop_plants:
        model = settings.loop_plants[drive % len(settings.loop_plants)]
        sim_settings = replace(sim_settings, plant=replace(sim_settings.plant, model=model))
    config = RunConfig(sim=sim_settings)
    name = settings.loop_controllers[drive % len(settings.loop_controllers)]
    controller = make_controller(name, ControllerContext(config=config))
    weights = str(settings.loop_weights) if settings.loop_weights else None
    perception = CNNPerception(settings.rig, PerceptionSettings(weights, scene_class=scene_class,
                                                                condition=condition))
    return controller, perception, make_estimator(None, perception, config), sim_settings


def _perturbed(record, rng: np.random.Generator, max_yaw: float):
    """``record`` with the car moved to a random lateral position on the road and yawed by
    up to ``max_yaw`` (perturbed poses, module notes); also the shift [m] and the yaw [rad]."""
    import dataclasses

    from ..sim.scene import Scene

    scene = record.scene
    road = scene.road
    d = float(rng.uniform(0.3, road.lanes * road.lane_width - 0.3))
    yaw = float(rng.uniform(-max_yaw, max_yaw))
    moved = Scene.at(road, scene.s, d, scene.heading + yaw, scene.vehicles)
    return dataclasses.replace(record, scene=moved), d - scene.d, yaw


def _row(frame: int, sequence: int, scene_class: str, condition: str, record, percept, road,
         vp) -> dict:
    """The table row of a recorded frame."""
    st, scene, cmap = record.state, record.scene, record.cmap
    lane = min(max(road.lane_of(scene.d), 0), road.lanes - 1)
    v = st[SPEED]
    # the longitudinal command as pedal positions: the speed law's acceleration over its limit
    accel = vp.speed_gain_per_s * (record.speed_cmd - v)
    row = {
        "frame": frame, "sequence": sequence, "scene_class": scene_class, "condition": condition,
        "augmented": False, "augment_lateral_m": 0.0, "augment_yaw_rad": 0.0, "t": record.t,
        "speed": v, "yaw_rate": st[YAW_RATE],
        "steer": st[STEER], "lat_accel": record.lat_accel, "x": st[X], "y": st[Y],
        "yaw": st[YAW], "s": scene.s, "d": scene.d, "heading": scene.heading,
        "lateral_offset": scene.d - road.lane_centre_d(lane), "lane_index": lane,
        "lane_width": road.lane_width, "curvature": float(road.curvature_at(scene.s)),
        "steering_wheel": record.steer_cmd * vp.steering_ratio,
        "accelerator": float(np.clip(accel / vp.max_accel_mps2, 0.0, 1.0)),
        "brake": float(np.clip(-accel / vp.max_decel_mps2, 0.0, 1.0)),
    }
    for name in MAP_COLUMNS:
        row[name] = float(getattr(cmap, name))
    for i, name in enumerate(VIEWS):
        for j, label in enumerate(LABEL_NAMES):
            row[f"{name}_{label}"] = float(percept.x[i, j])
        row[f"{name}_lane"] = bool(percept.lane[i])
        row[f"{name}_obstacle"] = bool(percept.obstacle[i])
        row[f"image_{name}"] = f"images/{frame:06d}_{name}.png"
        row[f"mask_{name}"] = f"masks/{frame:06d}_{name}.png"
    return row


def _write_frame(tmp: Path, row: dict, images: np.ndarray, masks: np.ndarray) -> None:
    for i, name in enumerate(VIEWS):
        cv2.imwrite(str(tmp / row[f"image_{name}"]), images[i], [cv2.IMWRITE_PNG_COMPRESSION, 1])
        cv2.imwrite(str(tmp / row[f"mask_{name}"]), masks[i] * 255,
                    [cv2.IMWRITE_PNG_COMPRESSION, 1])


def _augment(tmp: Path, rows: list[dict], count: int, rig: CameraRig, settings: GenerateSettings,
             rng: np.random.Generator, bar) -> None:
    """Recovery views: displaced, yawed copies of recorded frames (viewpoint transformation).

    View i of the displaced car is warped from the nearest real camera's image; its labels and
    mask are view i's, mapped by the ground homography from camera i to the displaced camera
    (exact: the labels are ground lines and a ground point).
    """
    if count <= 0 or not rows:
        return
    width, height = rig.image_size
    for src in rng.integers(0, len(rows), size=count).tolist():
        base = rows[src]
        # stay inside the lane, so that the views still show the ego lane and its neighbours
        room = 0.5 * base["lane_width"] - 0.3
        lo = max(-settings.max_lateral_m, -room - base["lateral_offset"])
        hi = min(settings.max_lateral_m, room - base["lateral_offset"])
        lateral = float(rng.uniform(lo, hi)) if lo < hi else 0.0
        yaw = float(rng.uniform(-settings.max_yaw_rad, settings.max_yaw_rad))
        frame = len(rows)
        row = dict(base, frame=frame, augmented=True, augment_lateral_m=lateral,
                   augment_yaw_rad=yaw, d=base["d"] + lateral,
                   heading=base["heading"] + yaw, lateral_offset=base["lateral_offset"] + lateral,
                   steering_wheel=math.nan, accelerator=math.nan, brake=math.nan)
        for name in MAP_COLUMNS[:6]:
            row[name] = base[name] - lateral
        images = np.empty((3, height, width, 3), np.uint8)
        masks = np.empty((3, height, width), np.uint8)
        for i, name in enumerate(VIEWS):
            target = displaced_camera(rig.cameras[i], lateral, yaw)
            k = nearest_camera(rig, target)
            image = cv2.imread(str(tmp / base[f"image_{VIEWS[k]}"]))
            images[i] = viewpoint_transform(image, np.zeros(5), False, rig.cameras[k], target)[0]
            x = np.array([base[f"{name}_{label}"] for label in LABEL_NAMES])
            xt = transform_labels(x, bool(base[f"{name}_obstacle"]), rig.cameras[i], target)
            mask = cv2.imread(str(tmp / base[f"mask_{name}"]), cv2.IMREAD_GRAYSCALE)
            masks[i] = cv2.warpPerspective(mask, viewpoint_homography(rig.cameras[i], target),
                                           (width, height), flags=cv2.INTER_NEAREST) > 127
            for j, label in enumerate(LABEL_NAMES):
                row[f"{name}_{label}"] = float(xt[j])
            row[f"image_{name}"] = f"images/{frame:06d}_{name}.png"
            row[f"mask_{name}"] = f"masks/{frame:06d}_{name}.png"
        _write_frame(tmp, row, images, masks)
        rows.append(row)
        bar.update(1)


def _write_table(rows: list[dict], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = {k: [r[k] for r in rows] for k in rows[0]}
    pq.write_table(pa.table(columns), path)
