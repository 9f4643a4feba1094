"""Analysis of runs: metrics (safety, tracking, smoothness, SAE J2944 reversals) and figures."""

from .metrics import lane_change_durations, rms, run_metrics, steering_reversal_rate

__all__ = ["lane_change_durations", "rms", "run_metrics", "steering_reversal_rate"]
