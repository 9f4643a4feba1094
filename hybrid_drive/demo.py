"""The main job, ``hybrid-drive demo``: the whole pipeline on the paper's scenario (a).

:func:`run_demo` drives four runs of ``paper-a`` with the arbiter: on the perception network's
reading of the rendered cameras, on the cameras' exact labels, and with a fault injected into
the learned policy (:data:`DEMO_FAULT`), behind the arbiter and alone; then it writes their
compare report and a sheet of the three camera views with the exact labels and the network's
reading. It returns what happened as lines of text; the command line only prints them.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

#: The learned-policy fault of the demo's last two runs.
DEMO_FAULT = "policy-saturated:start=10,duration=2"

INTRODUCTION = ("hybrid-drive demo: the whole pipeline on the paper's scenario (a) (two lanes, "
                "40 km/h, stopped cars appear ahead): three rendered cameras -> perception CNN "
                "-> eq. 2-6 -> Kalman filter -> Algorithms 1-2 -> LSTM and NMPC side by side -> "
                "Simplex arbiter; then the same on exact camera labels, and with a fault "
                f"injected into the learned policy ({DEMO_FAULT}), guarded and unguarded.")


class DemoError(ValueError):
    """The output folder cannot take the demo's outputs (nothing was written)."""


@dataclass
class DemoOutcome:
    """What the demo did.

    Attributes
    ----------
    lines : list of str
        One line per run (and a note under a perception run that had an incident).
    report : Path
        The compare report's folder.
    cameras : Path or None
        The camera sheet (None if the first obstacle never came within 50 m).
    """

    lines: list
    report: Path
    cameras: Path | None


def check_output(out: Path) -> Path:
    """The report folder under ``out``; DemoError if ``out`` or it cannot take the outputs
    (an earlier demo's report is replaced, anything else is kept)."""
    report = out / "report"
    if out.exists() and not out.is_dir():
        raise DemoError(f"--out {out} exists and is not a folder")
    if report.exists() and (not report.is_dir() or (any(report.iterdir())
                                                    and not (report / "report.md").exists())):
        raise DemoError(f"{report} exists and does not hold an earlier demo report")
    return report


def run_demo(out: Path, seed: int = 0, config=None, progress: bool = True,
             say: Callable[[str], None] | None = None) -> DemoOutcome:
    """Run the demo into ``out``.

    Parameters
    ----------
    out : Path
        Output folder (``report/`` and ``paper-a/cameras.png`` in it).
    seed : int
    config : RunConfig, optional
        The runs' settings.
    progress : bool
        A progress bar over the runs.
    say : callable, optional
        Called with :data:`INTRODUCTION` once ``out`` is checked, then with each run's line as
        soon as it is known (the command line prints them).

    Raises
    ------
    DemoError
        ``out`` cannot take the outputs (checked before anything runs).
    """
    from .analysis.compare import run_grid
    from .analysis.report import write_report
    from .config import RunConfig
    from .models.perception_cnn import load_perception
    from .runs import RunRequest

    report = check_output(out)
    config = config or RunConfig()
    say = say or (lambda line: None)
    say(INTRODUCTION)
    requests = [RunRequest("paper-a", "arbiter", seed, "cnn", "kf", "", config),
                RunRequest("paper-a", "arbiter", seed, "truth", "kf", "", config),
                RunRequest("paper-a", "arbiter", seed, "truth", "kf", DEMO_FAULT, config),
                RunRequest("paper-a", "arbiter-learned-only", seed, "truth", "kf", DEMO_FAULT,
                           config)]
    runs = run_grid(requests, jobs=2, progress=progress)
    lines = []
    for g in runs:
        if g.reference:
            continue
        for line in _run_lines(g.request, g.metrics):
            lines.append(line)
            say(line)
    if report.exists() and any(report.iterdir()):
        shutil.rmtree(report)  # an earlier demo's report (checked above)
    write_report(runs, report, "hybrid-drive demo" + (f" --seed {seed}" if seed else ""))
    cameras = out / "paper-a" / "cameras.png"
    drawn = camera_sheet(seed, cameras, load_perception())
    return DemoOutcome(lines, report, cameras if drawn else None)


def _run_lines(request, m: dict) -> list[str]:
    state = "completed" if m["completed"] else "NOT completed"
    faults = f" / faults {request.faults}" if request.faults else ""
    lines = [f"  {request.scenario} / {request.controller} / {request.perception} perception"
             f"{faults}: {state}, {m['collisions']} collisions, {m['lane_departures']} lane "
             f"departures, {m['time_on_learned_fraction']:.0%} of ticks on the LSTM, "
             f"{m['arbiter_switches']} switches, {m['minimal_risk_activations']} minimal-risk "
             f"manoeuvres"]
    if request.perception == "cnn" and (m["collisions"] or m["lane_departures"]):
        lines.append("    the perception network misread the scene (its accuracy and "
                     "closed-loop figures: docs/perception.md); the arbiter checks paths "
                     "against the lanes and obstacles perception reports, and cannot avoid what "
                     "it does not")
    return lines


def camera_sheet(seed: int, out: Path, model) -> bool:
    """Write the three camera views of paper-a at the tick the first obstacle is 50 m ahead
    or less, with the exact labels and ``model``'s reading of the same images; False (nothing
    written) if no obstacle comes that close."""
    import cv2
    import numpy as np

    from .analysis.perception_eval import draw_prediction
    from .camera import CameraRig
    from .models.perception_cnn import outputs_to_percepts
    from .registry import make_controller
    from .sim import BUILTIN_SCENARIOS, simulate
    from .sim.labels import exact_labels
    from .sim.render import Renderer
    from .sim.scenery import make_scenery

    seen = []

    def observe(record):
        if not seen and record.cmap.o_c <= 50.0:
            seen.append(record)

    result = simulate(BUILTIN_SCENARIOS["paper-a"], make_controller("driver"), seed=seed,
                      observer=observe)
    if not seen:
        return False
    record = seen[0]
    rig = CameraRig()
    scenery = make_scenery(result.road, "highway", "clear", np.random.default_rng(seed),
                           traffic=False)
    images = Renderer(rig, scenery).render(record.scene, np.random.default_rng(0))
    truth = exact_labels(record.scene, rig)
    kappa = float(result.road.curvature_at(record.scene.s))
    pred = outputs_to_percepts(model.outputs(images, curvature=kappa), model.arch)[0]
    sheet = np.hstack([draw_prediction(images[v], truth, pred, v) for v in range(3)])
    cv2.putText(sheet, f"paper-a t = {record.t:.1f} s, O_C = {record.cmap.o_c:.1f} m", (8, 16),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp.png")
    if not cv2.imwrite(str(tmp), sheet):
        raise OSError(f"cannot write {out}")
    tmp.replace(out)
    return True
