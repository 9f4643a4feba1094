"""Registers the model-based controllers; the heavy modules (CasADi, OSQP, python-control) load
only when a controller is built."""

from __future__ import annotations

from hybrid_drive.controllers import ControllerContext, register


@register("nmpc")
def _nmpc(context: ControllerContext):
    from .nmpc import NMPCSettings, NonlinearMPC

    return NonlinearMPC(context.vehicle, context.control_dt_s,
                        context.options.get("nmpc_settings", NMPCSettings()))


@register("lmpc")
def _lmpc(context: ControllerContext):
    from .lmpc import LinearMPC, LMPCSettings

    return LinearMPC(context.vehicle, context.control_dt_s,
                     context.options.get("lmpc_settings", LMPCSettings()))


@register("lqr")
def _lqr(context: ControllerContext):
    from .lqr import LQR, LQRSettings

    return LQR(context.vehicle, context.control_dt_s,
               context.options.get("lqr_settings", LQRSettings()))


@register("deepdriving")
def _deepdriving(context: ControllerContext):
    from .deepdriving import DeepDrivingRule

    return DeepDrivingRule(context.vehicle, context.control_dt_s)
