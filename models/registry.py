"""Registers the learned controller ``lstm``; torch loads only when it is built."""

from __future__ import annotations

from hybrid_drive.controllers import ControllerContext, register


@register("lstm")
def _lstm(context: ControllerContext):
    from .lstm_policy import LSTMController, load_policy

    return LSTMController(load_policy(context.options.get("policy_weights")), context.vehicle)
