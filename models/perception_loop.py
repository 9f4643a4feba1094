"""``hybrid-drive train perception-loop``: the committed row-anchor weights in one command.

The recipe (DAgger, Ross, Gordon & Bagnell 2011: run the learner, label the states it visits,
aggregate, retrain), every stage written into ``work`` and skipped when it is already there,
so an interrupted run resumes where it stopped (a training stage from its checkpoint):

1. ``base``: an RVD-like data set of driver-model drives on exact labels
   (:func:`~hybrid_drive.dataset.generate_dataset`), every scene class and condition, with
   recovery views and perturbed poses (the car anywhere across the road, yawed by up to
   0.15 rad: the states of a lane change and of a recovery);
2. ``round0.pt``: the row-anchor network trained on it, from scratch or from ``init``
   (weights of the same layers, whose anchors may be on the tangent lines: how the committed
   paint-anchor weights were made, docs/perception.md);
3. for each round k = 1 ... ``rounds``: ``loop{k}``, frames of closed-loop drives with the
   previous round's network reading the cameras (driver, LSTM and arbiter in turn, lane
   filter on; on ``loop_plants`` in turn), stored with the exact labels of the states they
   visited; then ``round{k}.pt``, the previous network trained further on ``base`` and every
   ``loop`` set so far;
4. the last round's weights are copied to ``out`` (and its JSON, which records the recipe).

The default budget is sized to take under 60 minutes on a 2-core machine.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from hybrid_drive._checks import require_each_of, require_int_at_least, require_positive

#: Peak learning rate of a training that starts from trained weights (later rounds, ``init``).
ROUND_LEARNING_RATE = 7e-4


@dataclass(frozen=True)
class LoopRecipe:
    """Settings of :func:`train_perception_loop` (saved beside the weights).

    Attributes
    ----------
    base_frames : int
        Frames of the base data set.
    loop_frames : int
        Frames of each round's closed-loop data set.
    rounds : int
        DAgger rounds after the first training (>= 0).
    base_epochs, round_epochs : int
        Epochs of the first and of each later round (the cosine schedule spans them).
    base_minutes, round_minutes : float
        Training budgets of the first and of each later round [min] (where one runs out
        first, the schedule follows the clock).
    loop_controllers : tuple of str
        Who drives the closed-loop drives, in turn.
    loop_plants : tuple of str
        The simulated cars of the closed-loop drives, in turn (``GenerateSettings.
        loop_plants``; empty: the kinematic bicycle). ``("kinematic", "nonlinear")`` adds the
        side-slipping poses of the Fiala car, whose safety fallback a network trained on the
        kinematic car's states alone can fail (docs/decisions.md).
    perturb_fraction : float
        Share of the frames rendered at a perturbed pose (base and loop sets).
    augment_fraction : float
        Share of the base set's frames that are recovery views by viewpoint transformation.
    anchors : {"paint", "tangent"}
        What the row anchors are trained on (:mod:`.row_anchor_cnn`).
    seed : int
        Seed of the data sets (the base set ``seed``, round k's ``seed + k``) and the training.
    """

    base_frames: int = 8000
    loop_frames: int = 1500
    rounds: int = 2
    base_epochs: int = 14
    round_epochs: int = 4
    base_minutes: float = 22.0
    round_minutes: float = 9.0
    loop_controllers: tuple = ("driver", "lstm", "arbiter")
    loop_plants: tuple = ()
    perturb_fraction: float = 0.3
    augment_fraction: float = 0.1
    anchors: str = "paint"
    seed: int = 21

    def __post_init__(self) -> None:
        require_int_at_least(self, ("base_frames", "loop_frames"), 2)
        require_int_at_least(self, ("base_epochs", "round_epochs"), 1)
        require_int_at_least(self, ("rounds", "seed"), 0)
        require_positive(self, ("base_minutes", "round_minutes"), "")
        if not (math.isfinite(self.perturb_fraction) and 0 <= self.perturb_fraction <= 1):
            raise ValueError(f"perturb_fraction must be in [0, 1], got "
                             f"{self.perturb_fraction!r}")
        from hybrid_drive.sim.vehicle import VEHICLE_MODELS

        # checked here, not 20 minutes in at the first round's data set
        require_each_of(self.loop_plants, VEHICLE_MODELS, "loop plant")


def train_perception_loop(work: Path, out: Path, recipe: LoopRecipe,
                          progress: bool = True, init: Path | None = None) -> dict:
    """Run the recipe (module notes) in ``work`` and write ``out`` and its JSON; round 0
    starts from ``init`` where given (at the later rounds' learning rate).

    Returns
    -------
    dict
        The final weights' training report, with ``recipe`` and per-stage ``stages`` (name,
        seconds; 0 for a stage found done).
    """
    from hybrid_drive.dataset import GenerateSettings, generate_dataset

    from .train_perception import PerceptionTrainSettings, train_perception

    work, out = Path(work), Path(out)
    work.mkdir(parents=True, exist_ok=True)
    stages = []

    def stage(name: str, done: bool, action, weights: Path | None = None) -> None:
        t0 = time.perf_counter()
        if not done:
            action()
        stages.append({"stage": name, "seconds": time.perf_counter() - t0, "skipped": done})
        if weights is not None:  # a training: the epochs it ran within its clock budget
            history = json.loads(weights.with_suffix(".json").read_text()).get("history", [])
            stages[-1]["epochs"] = len(history)

    base = work / "base"
    stage("base data", (base / "meta.json").is_file(), lambda: generate_dataset(
        base, GenerateSettings(frames=recipe.base_frames, seed=recipe.seed,
                               augment_fraction=recipe.augment_fraction,
                               perturb_fraction=recipe.perturb_fraction), progress))
    train = PerceptionTrainSettings(arch="rows", anchors=recipe.anchors,
                                    epochs=recipe.base_epochs, batch_size=32,
                                    learning_rate=2e-3 if init is None else ROUND_LEARNING_RATE,
                                    max_minutes=recipe.base_minutes,
                                    patience=recipe.base_epochs, seed=recipe.seed)
    weights = work / "round0.pt"
    sets = [base]

    def trainer(data, target, settings, init):
        def run():
            ckpt = target.with_suffix(target.suffix + ".ckpt")
            train_perception(list(data), target, settings, resume=ckpt.is_file(),
                             progress=progress, init=init)
        return run

    stage("round 0 training", weights.is_file(), trainer(sets, weights, train, init), weights)
    for k in range(1, recipe.rounds + 1):
        loop = work / f"loop{k}"
        stage(f"round {k} loop data", (loop / "meta.json").is_file(),
              lambda loop=loop, previous=weights, k=k: generate_dataset(
                  loop, GenerateSettings(frames=recipe.loop_frames, seed=recipe.seed + k,
                                         augment_fraction=0.0, frame_interval_s=0.25,
                                         perturb_fraction=recipe.perturb_fraction,
                                         loop_controllers=tuple(recipe.loop_controllers),
                                         loop_plants=tuple(recipe.loop_plants),
                                         loop_weights=str(previous)), progress))
        sets.append(loop)
        target = work / f"round{k}.pt"
        later = replace(train, epochs=recipe.round_epochs, learning_rate=ROUND_LEARNING_RATE,
                        max_minutes=recipe.round_minutes, patience=recipe.round_epochs)
        stage(f"round {k} training", target.is_file(),
              trainer(list(sets), target, later, weights), target)
        weights = target
    meta = json.loads(weights.with_suffix(".json").read_text())
    meta["recipe"] = asdict(recipe)
    meta["recipe_init"] = str(init) if init is not None else None
    meta["stages"] = stages
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    shutil.copyfile(weights, tmp)
    os.replace(tmp, out)
    mtmp = out.with_name(f".{out.stem}.json.tmp")
    mtmp.write_text(json.dumps(meta, indent=2) + "\n")
    os.replace(mtmp, out.with_suffix(".json"))
    return meta
