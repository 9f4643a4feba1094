"""The shared training loop: its learning-rate schedule by batches or by the clock, and the
budget that ends an epoch early with the schedule complete."""

from __future__ import annotations

import math
import time

import pytest
import torch

from hybrid_drive.models.fitting import cosine_factor, fit


def _problem(batches_seen: list, lrs: list, n: int = 40, sleep_s: float = 0.0):
    torch.manual_seed(0)
    model = torch.nn.Linear(2, 1)
    optimiser = torch.optim.SGD(model.parameters(), lr=0.1)
    x = torch.randn(n, 2)
    y = x @ torch.tensor([[1.0], [-2.0]])

    def train_step(indices, generator):
        lrs.append(optimiser.param_groups[0]["lr"])
        batches_seen.append(len(indices))
        loss = torch.nn.functional.mse_loss(model(x[indices]), y[indices])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        time.sleep(sleep_s)
        return float(loss.detach())

    def validate():
        return {"val_loss": float(torch.nn.functional.mse_loss(model(x), y).detach())}

    return model, optimiser, train_step, validate


def test_cosine_factor_runs_from_one_to_the_floor():
    assert cosine_factor(0.0) == 1.0 and cosine_factor(1.0) == pytest.approx(0.05)
    assert cosine_factor(0.5) == pytest.approx(0.525)


def test_without_a_binding_budget_the_schedule_follows_the_batches(tmp_path):
    seen, lrs = [], []
    model, opt, step, validate = _problem(seen, lrs)
    result = fit(model, opt, step, 40, validate, epochs=2, batch_size=10, patience=5, seed=0,
                 checkpoint=tmp_path / "c.ckpt", lr_schedule=cosine_factor, max_seconds=3600.0,
                 progress=False)
    assert result.stopped == "epochs" and len(seen) == 8
    want = [0.1 * cosine_factor(k / 8) for k in range(8)]
    assert lrs == pytest.approx(want, rel=1e-9)
    assert result.history[-1]["val_loss"] < result.history[0]["val_loss"]


def test_a_budget_shorter_than_the_epochs_ends_the_schedule_on_the_clock(tmp_path):
    seen, lrs = [], []
    model, opt, step, validate = _problem(seen, lrs, n=400, sleep_s=0.05)
    # 40 batches of 0.05 s would take 2 s; the budget allows about 0.5 s
    result = fit(model, opt, step, 400, validate, epochs=1, batch_size=10, patience=5, seed=0,
                 checkpoint=tmp_path / "c.ckpt", lr_schedule=cosine_factor, max_seconds=0.5,
                 progress=False)
    assert result.stopped == "budget"
    assert 3 <= len(seen) < 40 and result.history[-1]["batches"] == len(seen)
    # the learning rate decayed with the clock, well below where the batch count alone puts it
    assert lrs[-1] < 0.1 * cosine_factor((len(seen) - 1) / 40) - 0.01
    assert (tmp_path / "c.ckpt").exists() and math.isfinite(result.best_loss)


def test_a_scheduler_and_an_lr_schedule_are_not_taken_together(tmp_path):
    seen, lrs = [], []
    model, opt, step, validate = _problem(seen, lrs)
    with pytest.raises(ValueError):
        fit(model, opt, step, 40, validate, epochs=1, batch_size=10, patience=1, seed=0,
            checkpoint=tmp_path / "c.ckpt", lr_schedule=cosine_factor,
            scheduler=torch.optim.lr_scheduler.StepLR(opt, 1), progress=False)


def test_resuming_a_run_the_budget_ended_trains_and_records_nothing_more(tmp_path):
    seen, lrs = [], []
    model, opt, step, validate = _problem(seen, lrs, n=400, sleep_s=0.05)
    kwargs = dict(epochs=3, batch_size=10, patience=5, seed=0, checkpoint=tmp_path / "c.ckpt",
                  lr_schedule=cosine_factor, max_seconds=0.5, progress=False)
    first = fit(model, opt, step, 400, validate, **kwargs)
    assert first.stopped == "budget" and len(first.history) == 1
    steps = len(seen)
    again = fit(model, opt, step, 400, validate, resume=True, **kwargs)
    assert again.stopped == "budget" and len(seen) == steps
    assert again.history == first.history
