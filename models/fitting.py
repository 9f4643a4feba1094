"""The training loop both networks share: epochs of shuffled mini-batches, validation after
each epoch, early stopping, an optional wall-clock budget, and a checkpoint every epoch that an
interrupted run resumes from (model, optimiser, scheduler, random state, history).

Two ways of setting the learning rate: a torch ``scheduler`` stepped once per epoch, or an
``lr_schedule`` of the training's progress, stepped before every batch, where progress is the
larger of the share of all batches done and the share of the time budget spent: on a machine
fast enough for every epoch the schedule runs on batches alone (and a run repeats exactly); on
a slower one it follows the clock, and the budget ends the last epoch early with the schedule
complete instead of leaving an epoch out at a learning rate still high.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch


@dataclass
class FitResult:
    """What :func:`fit` returns.

    Attributes
    ----------
    best_state : dict
        State dict of the epoch with the lowest validation loss.
    best_loss : float
    history : list of dict
        Per epoch: ``epoch``, ``train_loss``, ``val_loss`` and whatever ``validate`` added.
    stopped : str
        ``epochs`` (all done), ``early`` (no improvement for ``patience`` epochs) or ``budget``.
    """

    best_state: dict
    best_loss: float
    history: list = field(default_factory=list)
    stopped: str = "epochs"


def fit(model: torch.nn.Module, optimiser: torch.optim.Optimizer,
        train_step: Callable[[torch.Tensor, torch.Generator], float], n_train: int,
        validate: Callable[[], dict], *, epochs: int, batch_size: int, patience: int,
        seed: int, checkpoint: Path, resume: bool = False,
        scheduler: torch.optim.lr_scheduler.LRScheduler | None = None,
        max_seconds: float | None = None, progress: bool = True,
        unit: str = "batch", lr_schedule: Callable[[float], float] | None = None
        ) -> FitResult:
    """Train ``model`` until ``epochs``, early stopping or the time budget.

    Parameters
    ----------
    model, optimiser
    train_step : callable
        ``train_step(indices, generator) -> loss``: one optimiser step on the training items
        ``indices``; random augmentation draws from ``generator`` (so a resumed run continues
        the same random sequence).
    n_train : int
        Number of training items.
    validate : callable
        ``validate() -> dict`` with at least ``val_loss`` (the model is in eval mode).
    epochs, batch_size, patience : int
    seed : int
        Seed of the shuffling and augmentation generator.
    checkpoint : Path
        Written after every epoch; read when ``resume`` and it exists.
    scheduler : LRScheduler, optional
        Stepped once per epoch.
    max_seconds : float, optional
        Wall-clock budget of the training itself. Without ``lr_schedule``: no epoch starts
        that would end past it (at the mean epoch time so far). With it: the batches stop
        when it is spent, and that epoch is validated as the last.
    progress : bool
        tqdm bar per epoch and one line per epoch.
    lr_schedule : callable, optional
        ``lr_schedule(progress) -> factor``: every parameter group's learning rate is its
        initial one times the factor, set before each batch; progress in [0, 1] (module
        notes). Not together with ``scheduler``.
    """
    from tqdm import tqdm

    if scheduler is not None and lr_schedule is not None:
        raise ValueError("give a scheduler or an lr_schedule, not both")
    for group in optimiser.param_groups:
        group.setdefault("initial_lr", group["lr"])
    batches = math.ceil(n_train / batch_size)
    generator = torch.Generator().manual_seed(seed)
    start, best, best_state, history, stale, spent = 0, math.inf, None, [], 0, 0.0
    if resume and checkpoint.exists():
        ckpt = torch.load(checkpoint, map_location="cpu", weights_only=True)
        model.load_state_dict(ckpt["model"])
        optimiser.load_state_dict(ckpt["optimiser"])
        if scheduler is not None and ckpt.get("scheduler") is not None:
            scheduler.load_state_dict(ckpt["scheduler"])
        generator.set_state(ckpt["generator"])
        start, best, stale = int(ckpt["epoch"]), float(ckpt["best"]), int(ckpt["stale"])
        best_state, history = ckpt["best_state"], list(ckpt["history"])
        spent = float(ckpt.get("seconds", 0.0))
    stopped = "epochs"
    for epoch in range(start, epochs):
        if lr_schedule is not None and max_seconds is not None and spent >= max_seconds:
            stopped = "budget"  # the schedule ran to its end on the clock
            break
        t0 = time.perf_counter()
        model.train()
        order = torch.randperm(n_train, generator=generator)
        total, seen, out_of_time = 0.0, 0, False
        for k, i in enumerate(tqdm(range(0, n_train, batch_size),
                                   desc=f"epoch {epoch + 1}/{epochs}", unit=unit, leave=False,
                                   disable=not progress)):
            if lr_schedule is not None:
                elapsed = spent + time.perf_counter() - t0
                if max_seconds is not None and elapsed >= max_seconds:
                    out_of_time = True
                    break
                done = max((epoch * batches + k) / (epochs * batches),
                           elapsed / max_seconds if max_seconds is not None else 0.0)
                factor = float(lr_schedule(min(done, 1.0)))
                for group in optimiser.param_groups:
                    group["lr"] = group["initial_lr"] * factor
            batch = order[i:i + batch_size]
            total += float(train_step(batch, generator)) * len(batch)
            seen += len(batch)
        model.eval()
        with torch.inference_mode():
            record = {"epoch": epoch + 1, "train_loss": total / max(seen, 1), **validate()}
        if out_of_time:
            record["batches"] = k  # of the epoch's, before the budget ended it
        if scheduler is not None:
            scheduler.step()
        history.append(record)
        val = float(record["val_loss"])
        if val < best - 1e-6:
            best, stale = val, 0
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            stale += 1
        spent += time.perf_counter() - t0
        torch.save({"model": model.state_dict(), "optimiser": optimiser.state_dict(),
                    "scheduler": scheduler.state_dict() if scheduler is not None else None,
                    "epoch": epoch + 1, "best": best, "stale": stale, "best_state": best_state,
                    "history": history, "generator": generator.get_state(), "seconds": spent},
                   checkpoint)
        if progress:
            extra = " ".join(f"{k} {v:.4g}" for k, v in record.items()
                             if k not in ("epoch",) and isinstance(v, float))
            print(f"epoch {epoch + 1}: {extra}", flush=True)
        if stale >= patience:
            stopped = "early"
            break
        if out_of_time:
            stopped = "budget"  # the clock ended this epoch part-way
            break
        if lr_schedule is None and max_seconds is not None and epoch + 1 < epochs and (
                spent + spent / (epoch + 1) > max_seconds):
            stopped = "budget"  # the next epoch would overrun the budget
            break
    if best_state is None:
        best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    return FitResult(best_state, best, history, stopped)


def cosine_factor(progress: float, floor: float = 0.05) -> float:
    """Cosine decay of the learning rate from 1 at progress 0 to ``floor`` at progress 1
    (an ``lr_schedule`` for :func:`fit`)."""
    return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))
