"""Performance figures for ``hybrid-drive bench`` (medians over repeats, measured in one run)."""

from __future__ import annotations

import os
import platform
import statistics
import time

import numpy as np


def _median_us(fn, number: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number * 1e6)
    return statistics.median(times)


def run_bench(repeats: int = 5) -> dict:
    """Measure the simulator's speed.

    Figures
    -------
    sim_realtime_factor
        Simulated seconds per wall second of a whole closed-loop run of the driver model on
        ``paper-a`` at state level (``--perception state``, no cameras): road construction,
        the cognitive map, the paper's algorithms, the controller, 100 Hz physics and logging;
        median over ``repeats`` runs.
    sim_control_tick_us
        Wall time per 20 Hz control tick of that run (median) [us].
    frenet_projection_us
        One warm-started Cartesian-to-Frenet projection on ``curved-highway`` [us].
    vehicle_physics_step_us
        One 100 Hz step of the kinematic bicycle with its actuator [us].
    sim_realtime_factor_truth, sim_realtime_factor_noisy
        As ``sim_realtime_factor`` with ``--perception truth`` and ``noisy`` (exact or noisy
        labels of the three cameras through the geometry of eq. 2-6 every tick).
    labels_us, geometry_us
        Exact labels of the three views of a scene, and the basic cognitive map from them by
        eq. 2-6 [us] (both run every tick with truth and noisy perception).
    render_fps
        Images of 320x240 drawn per second by one process, over one frame of every scene class
        and condition (3 images each) on a two-lane road with a curve and traffic; median.
    render_fps_2proc
        The same with two processes rendering at once (this machine's two cores), in images
        per second of both together.
    kf_step_us, kf_step_fraction_of_tick
        One step of the lane-state Kalman filter (prediction, six lines measured, gated and
        fused) [us], and that as a share of the 50 ms control period.
    nmpc_solve_ms_median, nmpc_solve_ms_p99, nmpc_ipopt_ms_median, lmpc_solve_ms_median
        Solve times of the same problem (the NMPC's horizon, ``mpc_horizon``) over every tick
        of three closed-loop ``paper-a`` runs (lane keeping and both lane changes) driven by
        each, the three solvers in turn: the fast NMPC (real-time iteration, one qrqp QP a
        tick), the NMPC with IPOPT, and the OSQP linear MPC [ms]; ``nmpc_speedup_vs_ipopt`` is
        the ratio of the medians.
    nmpc_dynamic_solve_ms_median, nmpc_dynamic_solve_ms_p99, lmpc_kinematic_solve_ms_median
        The same for the fast NMPC on the dynamic single-track prediction model (``nmpc.model
        = "dynamic"``) and for the linear MPC on the kinematic bicycle (``lmpc.model =
        "kinematic"``; its default is the dynamic model), in turn with the others.
    lstm_step_ms, lstm_stateful_step_ms
        One control tick of the ``lstm`` controller (features, ring buffer of 20 maps, the
        network at batch 1) [ms]; and, for comparison, one step of the same network carrying
        its hidden state instead (one map a tick) [ms].
    matmul_gflops
        A 2048 x 2048 float32 matrix multiply by torch, this machine's attainable rate
        [GFLOP/s], measured in the same run as the perception figures.
    perception_arch
        The committed default network these figures are of (``rows``: the row-anchor one).
    perception_imgs_per_s, perception_imgs_per_s_onnx
        Images per second through the committed perception network at batch 32 (inference,
        channels-last), by PyTorch and by ONNX Runtime (the ``hybrid-drive export`` graph).
    perception_frame_ms, perception_frame_ms_onnx
        One tick's three views, uint8 images to X, by each [ms] (median); target <= 5 ms.
    perception_frame_ms_paper
        The same for the paper's network (``--arch paper``) in float32, in the same run.
    perception_efficiency, perception_efficiency_onnx
        Achieved FLOP/s at batch 32 (``perception_gflop_per_image`` x images/s) over
        ``matmul_gflops``.
    matmul_gflops_bf16, perception_imgs_per_s_bf16, perception_frame_ms_bf16
    perception_efficiency_bf16
        The same in bfloat16 (``PerceptionModel.precision = "bf16"``, the matrix multiply of
        bfloat16 matrices; the efficiency is over that rate); None where oneDNN has no
        bfloat16 kernels on this CPU.
    sim_realtime_factor_cnn
        ``sim_realtime_factor`` with ``--perception cnn`` (rendering and the network every
        tick), one run.
    control_tick_ms_p99, control_tick_ms_median, control_tick_ms_max
        The whole car-side stack for one tick, :class:`~hybrid_drive.pipeline.Pipeline` with
        the committed perception CNN, the Kalman filter and the ``arbiter`` (LSTM and NMPC
        side by side, the safety check with its recovery NMPC): three rendered 320x240 images
        and the vehicle readings in, steering and speed out [ms], over every tick of
        ``paper-a`` (both lane changes) replayed ``repeats`` times (the images rendered
        beforehand: a car's cameras deliver them); target p99 <= 10 ms.
    control_tick_ms_p99_without_cnn, control_tick_ms_median_without_cnn
        The same ticks without the network: hold and freshness, eq. 2-6, the filter,
        Algorithms 1-2 and the arbiter [ms].
    control_tick_ms_*_onnx
        The same figures with the network on ONNX Runtime
        (:func:`~hybrid_drive.models.export.use_onnx_runtime`).
    control_tick_ms_*_bf16
        The same figures with the network in bfloat16 on PyTorch (None without bfloat16
        kernels).
    env_step_us, env_simulate_tick_us, env_step_vs_simulate_tick, python_loop_ns
        The Gymnasium environment against the loop it wraps (:func:`run_env_bench`).
    """
    from .registry import make_controller
    from .sim import BUILTIN_SCENARIOS, SimSettings, Vehicle, simulate
    from .sim.road import Road
    from .types import SPEED, STATE_SIZE

    from .registry import make_perception

    scenario = BUILTIN_SCENARIOS["paper-a"]
    controller = make_controller("driver")
    state = make_perception("state")
    simulate(scenario, controller, seed=0, perception=state)  # warm-up
    factors, tick_us, sim_s = [], [], 0.0
    for _ in range(repeats):
        result = simulate(scenario, controller, seed=0, perception=state)
        sim_s = result.sim_time_s
        factors.append(result.sim_time_s / result.wall_time_s)
        tick_us.append(result.wall_time_s / len(result.log["t"]) * 1e6)

    road = Road(BUILTIN_SCENARIOS["curved-highway"].road)
    x, y = road.to_cartesian(400.0, 5.0)
    x, y = float(x), float(y)
    _, _, _, hint = road.to_frenet(x, y)
    frenet = _median_us(lambda: road.to_frenet(x, y, hint), 2000, repeats)

    state = np.zeros(STATE_SIZE)
    state[SPEED] = 11.0
    vehicle = Vehicle(SimSettings().vehicle, "kinematic", 0.01, state)
    physics = _median_us(lambda: vehicle.advance(0.01, 11.0, 1), 2000, repeats)

    camera_modes = {}
    for mode in ("truth", "noisy"):
        rates = []
        for _ in range(repeats):
            result = simulate(scenario, controller, seed=0, perception=make_perception(mode))
            rates.append(result.sim_time_s / result.wall_time_s)
        camera_modes[mode] = statistics.median(rates)
    labels_us, geometry_us = _perception_us(repeats)
    kf_us = _kf_step_us(repeats)
    mpc = _mpc_solve_ms(rounds=3)
    lstm = _lstm_step_ms(repeats)
    fps = _render_fps(repeats)
    fps2 = _render_fps_parallel(repeats)
    cnn = _perception_cnn(repeats)
    if cnn["perception_imgs_per_s"] is not None:
        result = simulate(scenario, controller, seed=0, perception=make_perception("cnn"))
        cnn["sim_realtime_factor_cnn"] = round(result.sim_time_s / result.wall_time_s, 2)
        cnn.update(_control_tick(repeats))
    env = run_env_bench(repeats)
    return {
        "sim_realtime_factor": round(statistics.median(factors), 1),
        "sim_realtime_factor_min": round(min(factors), 1),
        "sim_scenario": scenario.name,
        "sim_controller": "driver",
        "sim_simulated_s": round(sim_s, 2),
        "sim_control_tick_us": round(statistics.median(tick_us), 2),
        "frenet_projection_us": round(frenet, 3),
        "vehicle_physics_step_us": round(physics, 3),
        "sim_realtime_factor_truth": round(camera_modes["truth"], 1),
        "sim_realtime_factor_noisy": round(camera_modes["noisy"], 1),
        "labels_us": round(labels_us, 2),
        "geometry_us": round(geometry_us, 2),
        "kf_step_us": round(kf_us, 2),
        "kf_step_fraction_of_tick": round(kf_us * 1e-6 / SimSettings().control_dt_s, 5),
        **mpc,
        **lstm,
        "render_fps": round(fps, 1),
        "render_fps_2proc": round(fps2, 1),
        "render_size": "320x240",
        **cnn,
        **env,
        "repeats": repeats,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "platform": platform.platform()},
    }


def _control_tick(repeats: int) -> dict:
    """``control_tick_ms_*``, ``control_tick_ms_*_bf16`` and ``control_tick_ms_*_onnx`` (see
    :func:`run_bench`): the drive is recorded and its images rendered once, then replayed with
    the network on PyTorch (float32, then bfloat16) and on ONNX Runtime."""
    from .registry import make_controller
    from .models.export import use_onnx_runtime
    from .models.perception_cnn import bf16_kernels, load_perception
    from .pipeline import Pipeline
    from .sim import BUILTIN_SCENARIOS, simulate
    from .sim.render import Renderer
    from .sim.scenery import make_scenery

    scenario = BUILTIN_SCENARIOS["paper-a"]
    records = []
    result = simulate(scenario, make_controller("arbiter"), seed=0,
                      observer=records.append)
    pipe = Pipeline(make_controller("arbiter"), perception_model=load_perception())
    renderer = Renderer(pipe.rig, make_scenery(result.road, "highway", "clear",
                                               np.random.default_rng(0), traffic=False))
    rng = np.random.default_rng(0)
    frames = [renderer.render(r.scene, rng) for r in records]
    figures = _replayed_ticks(pipe, scenario, records, frames, result.log, repeats)
    bf16 = dict.fromkeys(figures)
    if bf16_kernels():
        pipe.perception_model.precision = "bf16"
        bf16 = _replayed_ticks(pipe, scenario, records, frames, result.log, repeats)
        pipe.perception_model.precision = "fp32"
    use_onnx_runtime(pipe.perception_model)
    onnx = _replayed_ticks(pipe, scenario, records, frames, result.log, repeats)
    return {**figures, **{f"{k}_onnx": v for k, v in onnx.items()},
            **{f"{k}_bf16": v for k, v in bf16.items()}}


def _replayed_ticks(pipe, scenario, records, frames, log, repeats: int) -> dict:
    """The ``control_tick_ms_*`` figures of ``pipe`` (with a new lane filter) over the
    recorded ticks and their images, ``repeats`` times."""
    from .estimators import LaneKalmanFilter
    from .types import SPEED, STEER, YAW_RATE, NavCommand

    ticks, rest = [], []
    pipe.estimator = LaneKalmanFilter.of(pipe.rig, pipe.vehicle)
    for _ in range(repeats):
        pipe.reset(0)  # the filter too
        for k, (rec, images) in enumerate(zip(records, frames)):
            st = rec.state
            t0 = time.perf_counter()
            kappa = float(log["curvature_true"][k])
            percept = pipe.perceive(images, kappa)  # step(images=...) is these two calls
            t1 = time.perf_counter()
            pipe.step(rec.t, percept=percept, speed=st[SPEED], yaw_rate=st[YAW_RATE],
                      steer=st[STEER], nav=NavCommand(int(log["g_navi"][k])),
                      curvature=kappa,
                      desired_speed=scenario.desired_speed_mps)
            t2 = time.perf_counter()
            ticks.append(t2 - t0)
            rest.append(t2 - t1)
    ms = np.array(ticks) * 1e3
    return {"control_tick_ms_p99": round(float(np.percentile(ms, 99)), 2),
            "control_tick_ms_median": round(float(np.median(ms)), 2),
            "control_tick_ms_max": round(float(ms.max()), 2),
            "control_tick_count": int(ms.size),
            "control_tick_ms_p99_without_cnn": round(float(np.percentile(rest, 99)) * 1e3, 2),
            "control_tick_ms_median_without_cnn": round(float(np.median(rest)) * 1e3, 2)}


def _render_setup():
    from .camera import CameraRig
    from .sim.render import Renderer
    from .sim.road import Road, RoadSpec, Segment
    from .sim.scene import Scene
    from .sim.scenery import CONDITIONS, SCENE_CLASSES, make_scenery

    road = Road(RoadSpec(lanes=2, lane_width_m=3.5, segments=(
        Segment("straight", 150.0), Segment("arc", 600.0, 1 / 400.0))))
    rig = CameraRig()
    jobs = []
    for i, scene_class in enumerate(SCENE_CLASSES):
        for j, condition in enumerate(CONDITIONS):
            rng = np.random.default_rng(100 * i + j)
            scenery = make_scenery(road, scene_class, condition, rng)
            scene = Scene.at(road, 120.0 + 10 * j, 1.9, 0.02, scenery.traffic)
            jobs.append((Renderer(rig, scenery), scene))
    return jobs


def _render_images_per_s(jobs, rounds: int) -> float:
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(rounds):
        for renderer, scene in jobs:
            renderer.render(scene, rng)
    return 3 * rounds * len(jobs) / (time.perf_counter() - t0)


def _render_fps(repeats: int) -> float:
    jobs = _render_setup()
    _render_images_per_s(jobs, 1)  # warm-up
    return statistics.median(_render_images_per_s(jobs, 5) for _ in range(repeats))


def _render_worker(rounds: int) -> float:
    jobs = _render_setup()
    _render_images_per_s(jobs, 1)
    return _render_images_per_s(jobs, rounds)


def _render_fps_parallel(repeats: int, workers: int = 2) -> float:
    """Images per second of ``workers`` processes rendering at the same time (sum)."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(workers) as pool:
        pool.map(_render_worker, [1] * workers)  # start-up and warm-up
        rates = [sum(pool.map(_render_worker, [5] * workers)) for _ in range(repeats)]
    return statistics.median(rates)


def _perception_us(repeats: int) -> tuple[float, float]:
    from .camera import CameraRig
    from .geometry import basic_cognitive_map
    from .sim.labels import exact_labels
    from .sim.road import Road, RoadSpec
    from .sim.scene import Scene, SceneVehicle

    road = Road(RoadSpec(lanes=3))
    rig = CameraRig()
    scene = Scene.at(road, 100.0, 5.0, 0.02, (SceneVehicle(150.0, 5.25, lane=1),))
    percept = exact_labels(scene, rig)
    labels = _median_us(lambda: exact_labels(scene, rig), 500, repeats)
    geometry = _median_us(lambda: basic_cognitive_map(percept, rig, 2.14), 500, repeats)
    return labels, geometry


def _kf_step_us(repeats: int) -> float:
    from .camera import CameraRig
    from .estimators import LaneKalmanFilter
    from .sim import SimSettings
    from .sim.labels import exact_labels
    from .sim.road import Road, RoadSpec
    from .sim.scene import Scene

    vp = SimSettings().vehicle
    rig = CameraRig()
    percept = exact_labels(Scene.at(Road(RoadSpec(lanes=3)), 100.0, 5.0, 0.02), rig)
    kf = LaneKalmanFilter.of(rig, vp)
    for _ in range(50):
        kf.step(percept, 11.0, 0.01, 0.005, 0.05)
    return _median_us(lambda: kf.step(percept, 11.0, 0.01, 0.005, 0.05), 500, repeats)


def _mpc_solve_ms(rounds: int = 1) -> dict:
    """Solve times over ``rounds`` runs of each solver, taken in turn (the machine's speed
    drifts within a bench run: the fast NMPC's ratio to IPOPT comes from the same minutes)."""
    from .config import RunConfig
    from .planners.settings import NMPCSettings
    from .registry import ControllerContext, make_controller
    from .sim import BUILTIN_SCENARIOS, simulate

    scenario = BUILTIN_SCENARIOS["paper-a"]
    times = {"nmpc": [], "nmpc_ipopt": [], "nmpc_dynamic": [], "lmpc": [], "lmpc_kinematic": []}
    for _ in range(rounds):
        for key, name, settings in (
                ("nmpc", "nmpc", {}),
                ("nmpc_ipopt", "nmpc", {"nmpc.solver": "ipopt"}),
                ("nmpc_dynamic", "nmpc", {"nmpc.model": "dynamic"}),
                ("lmpc", "lmpc", {}),
                ("lmpc_kinematic", "lmpc", {"lmpc.model": "kinematic"})):
            controller = make_controller(name, ControllerContext(
                config=RunConfig().with_values(settings)))
            log = simulate(scenario, controller, seed=0).log
            times[key].append(log["diag_solve_time_s"] * 1e3)
    times = {key: np.concatenate(t) for key, t in times.items()}
    out = {"nmpc_solve_ms_median": round(float(np.median(times["nmpc"])), 4),
           "nmpc_solve_ms_p99": round(float(np.percentile(times["nmpc"], 99)), 4),
           "nmpc_ipopt_ms_median": round(float(np.median(times["nmpc_ipopt"])), 4),
           "nmpc_dynamic_solve_ms_median": round(float(np.median(times["nmpc_dynamic"])), 4),
           "nmpc_dynamic_solve_ms_p99": round(float(np.percentile(times["nmpc_dynamic"], 99)),
                                              4),
           "lmpc_solve_ms_median": round(float(np.median(times["lmpc"])), 4),
           "lmpc_kinematic_solve_ms_median": round(float(np.median(times["lmpc_kinematic"])),
                                                   4)}
    out["nmpc_speedup_vs_ipopt"] = round(out["nmpc_ipopt_ms_median"]
                                         / out["nmpc_solve_ms_median"], 1)
    nmpc = NMPCSettings()
    out["mpc_horizon"] = f"{nmpc.horizon_steps} x {nmpc.step_s} s"
    return out


def _median_s(fn, repeats: int, number: int = 1) -> float:
    fn()
    return _median_us(fn, number, repeats) * 1e-6


def _perception_cnn(repeats: int) -> dict:
    """Figures of the committed perception network (see :func:`run_bench`) with torch's thread
    count (and as many for ONNX Runtime)."""
    import tempfile
    from pathlib import Path

    import torch

    threads = torch.get_num_threads()

    from .models.perception_cnn import (COMMITTED_WEIGHTS, DEFAULT_WEIGHTS, bf16_kernels,
                                        images_to_tensor, load_perception, network_flops)

    bf16 = ("matmul_gflops_bf16", "perception_imgs_per_s_bf16", "perception_frame_ms_bf16",
            "perception_efficiency_bf16")
    keys = ("matmul_gflops", "perception_imgs_per_s", "perception_imgs_per_s_onnx",
            "perception_frame_ms", "perception_frame_ms_onnx", "perception_efficiency",
            "perception_efficiency_onnx", "perception_gflop_per_image",
            "perception_threads", "perception_arch", "perception_frame_ms_paper") + bf16
    if not DEFAULT_WEIGHTS.exists():
        return dict.fromkeys(keys)
    from .models.export import export_onnx, onnx_session

    model = load_perception()
    arch = model.arch
    flops = network_flops(arch)
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (3, arch.height, arch.width, 3), dtype=np.uint8)
    batch = 32
    images = torch.rand(batch, 3, *arch.input_size).contiguous(
        memory_format=torch.channels_last)
    views = torch.arange(batch) % 3
    a, b = torch.rand(2048, 2048), torch.rand(2048, 2048)
    with torch.inference_mode():
        matmul = 2 * 2048 ** 3 / _median_s(lambda: a @ b, repeats, 5) / 1e9
        torch_batch = _median_s(lambda: model.net(images, views), repeats)
    torch_frame = _median_s(lambda: model.outputs(frame), repeats, 10)
    paper_frame = None
    if COMMITTED_WEIGHTS["paper"].exists():
        paper = load_perception(arch="paper")
        paper_frame = round(1e3 * _median_s(lambda: paper.outputs(frame), repeats, 10), 2)
    figures = dict.fromkeys(bf16)
    if bf16_kernels():
        a16, b16 = a.bfloat16(), b.bfloat16()
        with torch.inference_mode():
            matmul16 = 2 * 2048 ** 3 / _median_s(lambda: a16 @ b16, repeats, 5) / 1e9
            with torch.autocast("cpu", dtype=torch.bfloat16):  # as PerceptionModel.outputs
                rate16 = batch / _median_s(lambda: model.net(images, views), repeats)
        model.precision = "bf16"
        frame16 = _median_s(lambda: model.outputs(frame), repeats, 10)
        model.precision = "fp32"
        figures = {"matmul_gflops_bf16": round(matmul16, 1),
                   "perception_imgs_per_s_bf16": round(rate16, 1),
                   "perception_frame_ms_bf16": round(1e3 * frame16, 2),
                   "perception_efficiency_bf16": round(rate16 * flops / (matmul16 * 1e9), 3)}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "perception.onnx"
        export_onnx(model, path)
        session = onnx_session(path, threads=threads)
        feed = {k: a.contiguous().numpy() for k, a in model.inputs(images, views).items()}
        tick = {k: a.numpy() for k, a in model.inputs(images[:3], torch.arange(3)).items()}
        onnx_batch = _median_s(lambda: session.run(None, feed), repeats)

        def onnx_tick():  # the same conversion from uint8 BGR as the PyTorch path
            tick["images"] = images_to_tensor(frame, arch).contiguous().numpy()
            return session.run(None, tick)

        onnx_frame = _median_s(onnx_tick, repeats, 10)
    rate, rate_onnx = batch / torch_batch, batch / onnx_batch
    return {"matmul_gflops": round(matmul, 1), "perception_threads": threads,
            "perception_arch": arch.kind, "perception_frame_ms_paper": paper_frame,
            "perception_gflop_per_image": round(flops / 1e9, 4),
            "perception_imgs_per_s": round(rate, 1),
            "perception_imgs_per_s_onnx": round(rate_onnx, 1),
            "perception_frame_ms": round(1e3 * torch_frame, 2),
            "perception_frame_ms_onnx": round(1e3 * onnx_frame, 2),
            "perception_efficiency": round(rate * flops / (matmul * 1e9), 3),
            "perception_efficiency_onnx": round(rate_onnx * flops / (matmul * 1e9), 3),
            **figures}


def _lstm_step_ms(repeats: int) -> dict:
    import torch

    from .models.lstm_policy import DEFAULT_WEIGHTS, LSTMController, features, load_policy
    from .sim import SimSettings
    from .types import CognitiveMap, ControlObservation, Intention, LaneState

    if not DEFAULT_WEIGHTS.exists():
        return {"lstm_step_ms": None, "lstm_stateful_step_ms": None}
    policy = load_policy()
    ctrl = LSTMController(policy, SimSettings().vehicle)
    cmap = CognitiveMap(1.5, -2.0, 5.0, 1.5, -2.0, -5.5, 0.01, 80.0, 100.0, 0.0, 0.0,
                        Intention.STAY, 11.0, 0.01, 0.005, -0.25)
    obs = ControlObservation(0.0, cmap, LaneState(0.25, 0.01, 3.5, 0.0), 11.0, 0.005, 0.05)
    for _ in range(30):
        ctrl.step(obs)
    ring = _median_us(lambda: ctrl.step(obs), 300, repeats) / 1e3
    x = torch.from_numpy(features(cmap))[None, None]
    state = None

    @torch.inference_mode()
    def stateful():
        nonlocal state
        r = policy.dense_in((x - policy.mean) / policy.std)
        h, state = policy.lstm(r, state)
        return policy.dense_out(h[:, -1])

    for _ in range(30):
        stateful()
    return {"lstm_step_ms": round(ring, 4),
            "lstm_stateful_step_ms": round(_median_us(stateful, 300, repeats) / 1e3, 4)}


#: The sweep benchmark's workload: ``runs`` seeds of this, without driver references.
SWEEP_BENCH_SPEC = {"scenarios": ["paper-a"], "controllers": ["nmpc"], "perception": "truth",
                    "reference": False}


class _Replay:
    """A controller that sends recorded commands, one a tick (no cost of its own)."""

    name = "replay"

    def __init__(self, commands) -> None:
        self.commands = list(commands)

    def reset(self, seed=None) -> None:
        self._i = 0

    def step(self, obs):
        from .types import SteeringCommand

        u = self.commands[min(self._i, len(self.commands) - 1)]
        self._i += 1
        return SteeringCommand(u, self.name)


def run_env_bench(repeats: int = 5) -> dict:
    """The Gymnasium environment's step against the simulator's tick it wraps.

    Figures
    -------
    env_step_us
        One ``step`` of ``hybrid_drive/LaneChange-v0`` in ``map`` mode on truth perception,
        over a whole ``paper-a`` episode (median over ``repeats`` episodes) [us].
    env_simulate_tick_us
        One tick of :func:`~hybrid_drive.sim.simulate` of the same run (same perception,
        filter and tracker), the same commands sent by a controller that replays them [us].
    env_step_vs_simulate_tick
        The ratio of the two (target <= 2).
    python_loop_ns
        One iteration of a plain Python loop, the machine's speed in the same run [ns].

    None for every figure when gymnasium is not installed (the ``.[gym]`` extra).
    """
    try:
        from .envs import LaneChangeEnv
    except ImportError:
        return {"env_step_us": None, "env_simulate_tick_us": None,
                "env_step_vs_simulate_tick": None, "python_loop_ns": None}
    from .runs import RunRequest, compose
    from .sim import simulate

    reference = compose(RunRequest("paper-a", "driver"))
    drive = simulate(reference.scenario, seed=0, settings=reference.settings,
                     perception=reference.perception, pipeline=reference.pipeline)
    commands = drive.log["steer_cmd"]
    replay = compose(RunRequest("paper-a", "driver"), controller=_Replay(commands))
    env = LaneChangeEnv("paper-a", observation="map", perception="truth")
    env_us, sim_us = [], []
    for _ in range(repeats + 1):  # the first of each is a warm-up
        env.reset(seed=0)
        t0, n, done = time.perf_counter(), 0, False
        while not done:
            _, _, terminated, truncated, _ = env.step([commands[min(n, len(commands) - 1)]])
            n += 1
            done = terminated or truncated
        env_us.append((time.perf_counter() - t0) / n * 1e6)
        result = simulate(replay.scenario, seed=0, settings=replay.settings,
                          perception=replay.perception, pipeline=replay.pipeline)
        sim_us.append(result.wall_time_s / len(result.log["t"]) * 1e6)
    env_step, sim_tick = statistics.median(env_us[1:]), statistics.median(sim_us[1:])

    def loop() -> None:
        for _ in range(100_000):
            pass

    return {"env_step_us": round(env_step, 1), "env_simulate_tick_us": round(sim_tick, 1),
            "env_step_vs_simulate_tick": round(env_step / sim_tick, 3),
            "python_loop_ns": round(_median_us(loop, 3, repeats) * 1e3 / 100_000, 2)}


def run_sweep_bench(repeats: int = 3, runs: int = 32) -> dict:
    """Throughput of ``hybrid-drive sweep`` on each backend with 1 and 2 workers.

    The same sweep (:data:`SWEEP_BENCH_SPEC`, ``runs`` seeds: the NMPC on ``paper-a`` with
    truth perception, about 0.5 s of work a run) into a new folder per measurement, the four
    configurations interleaved ``repeats`` times; medians.

    Figures
    -------
    sweep_local_runs_per_s_1, sweep_local_runs_per_s_2, sweep_ray_runs_per_s_1, ..._2
        Runs per second of the whole command's work (start of the worker pool or of a local
        Ray included, the report not) with 1 and 2 workers.
    sweep_local_speedup_2, sweep_ray_speedup_2
        2-worker over 1-worker runs per second, per backend.
    sweep_local_steady_runs_per_s_1, ..._2, sweep_ray_steady_runs_per_s_1, ..._2
        The rate once every worker has delivered its first run (start-up of the workers,
        imports and the first CasADi build left out): (runs - workers) / (time of the last
        row - time of the workers-th row).
    sweep_local_steady_speedup_2, sweep_ray_steady_speedup_2
        Their 2-worker over 1-worker ratios.
    sweep_ray_startup_s
        Seconds to start the local Ray (``ray.init``).
    sweep_ray_overhead_per_run_ms_1, sweep_ray_overhead_per_run_ms_2
        Ray's cost per run against the local backend with as many workers, from the steady
        rates: workers / Ray's rate - workers / the local rate [ms of a worker per run]
        (Ray's start-up is ``sweep_ray_startup_s``; it also starts its workers then, so a
        comparison of whole wall times would credit Ray with the local pool's start).
    """
    import shutil
    import tempfile
    from pathlib import Path

    from .sweep import run_sweep, spec_from_dict

    spec = spec_from_dict({**SWEEP_BENCH_SPEC, "seeds": runs})
    walls: dict = {(b, w): [] for b in ("local", "ray") for w in (1, 2)}
    starts = []
    root = Path(tempfile.mkdtemp(prefix="hybrid-drive-sweep-bench-"))
    try:
        for rep in range(repeats):
            for (backend, workers), times in walls.items():
                folder = root / f"{backend}-{workers}-{rep}"
                outcome = run_sweep(spec, folder, backend, workers, progress=False)
                if outcome.finished != runs or outcome.errors:
                    raise RuntimeError(f"sweep bench: {backend} x {workers} finished "
                                       f"{outcome.finished} of {runs} runs, "
                                       f"{outcome.errors} errors")
                arrived = outcome.row_times_s
                steady = (runs - workers) / (arrived[-1] - arrived[workers - 1])
                times.append((outcome.wall_s, outcome.startup_s, steady))
                if backend == "ray":
                    starts.append(outcome.startup_s)
    finally:
        shutil.rmtree(root, ignore_errors=True)

    def rate(b, w):
        return runs / statistics.median(t for t, _, _ in walls[(b, w)])

    def steady(b, w):
        return statistics.median(r for _, _, r in walls[(b, w)])

    def overhead_ms(w):
        return (w / steady("ray", w) - w / steady("local", w)) * 1e3

    return {
        "sweep_workload": f"{runs} runs: nmpc on paper-a, truth perception, no references",
        "sweep_local_runs_per_s_1": round(rate("local", 1), 3),
        "sweep_local_runs_per_s_2": round(rate("local", 2), 3),
        "sweep_ray_runs_per_s_1": round(rate("ray", 1), 3),
        "sweep_ray_runs_per_s_2": round(rate("ray", 2), 3),
        "sweep_local_speedup_2": round(rate("local", 2) / rate("local", 1), 2),
        "sweep_ray_speedup_2": round(rate("ray", 2) / rate("ray", 1), 2),
        **{f"sweep_{b}_steady_runs_per_s_{w}": round(steady(b, w), 3)
           for b in ("local", "ray") for w in (1, 2)},
        "sweep_local_steady_speedup_2": round(steady("local", 2) / steady("local", 1), 2),
        "sweep_ray_steady_speedup_2": round(steady("ray", 2) / steady("ray", 1), 2),
        "sweep_ray_startup_s": round(statistics.median(starts), 2),
        "sweep_ray_overhead_per_run_ms_1": round(overhead_ms(1), 1),
        "sweep_ray_overhead_per_run_ms_2": round(overhead_ms(2), 1),
        "repeats": repeats,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "platform": platform.platform()},
    }
