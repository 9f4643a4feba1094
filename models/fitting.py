"""The training loop both networks share: epochs of shuffled mini-batches, validation after
each epoch, early stopping, an optional wall-clock budget, and a checkpoint every epoch that an
interrupted run resumes from (model, optimiser, scheduler, random state, history).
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
        unit: str = "batch", scheduler_interval: str = "epoch") -> FitResult:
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
        Stepped once per epoch, or after every batch with ``scheduler_interval="batch"``.
    max_seconds : float, optional
        Wall-clock budget of the training itself: no epoch starts that would end past it (at
        the mean epoch time so far).
    progress : bool
        tqdm bar per epoch and one line per epoch.
    """
    from tqdm import tqdm

    if scheduler_interval not in ("epoch", "batch"):
        raise ValueError(f"scheduler_interval must be 'epoch' or 'batch', got "
                         f"{scheduler_interval!r}")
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
        t0 = time.perf_counter()
        model.train()
        order = torch.randperm(n_train, generator=generator)
        total = 0.0
        for i in tqdm(range(0, n_train, batch_size), desc=f"epoch {epoch + 1}/{epochs}",
                      unit=unit, leave=False, disable=not progress):
            batch = order[i:i + batch_size]
            total += float(train_step(batch, generator)) * len(batch)
            if scheduler is not None and scheduler_interval == "batch":
                scheduler.step()
        model.eval()
        with torch.inference_mode():
            record = {"epoch": epoch + 1, "train_loss": total / max(n_train, 1), **validate()}
        if scheduler is not None and scheduler_interval == "epoch":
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
        if max_seconds is not None and epoch + 1 < epochs and (
                spent + spent / (epoch + 1) > max_seconds):
            stopped = "budget"  # the next epoch would overrun the budget
            break
    if best_state is None:
        best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    return FitResult(best_state, best, history, stopped)
