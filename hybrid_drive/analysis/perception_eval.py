"""Evaluation of a perception network as the paper evaluates it (sec. V-A-2).

Per scene class and per condition (the rows of the paper's tables), and per view (left, middle,
right camera) and pose ("driven" frames against the "recovery view" frames, which the data set
makes by a viewpoint transformation of a driven frame), over the labelled views of a data set:

- **Free space** (eq. 12-14 and Table "free-space detection"): the predicted free space of a
  view is the region between its two predicted boundary lines from the bottom row up to the
  predicted obstacle row (or, with no obstacle, the row of ``max_range_m``); precision, recall
  and F1 over the perspective image's pixels against the data set's mask, per image, then
  averaged (the paper's mean precision / recall / F1). A view whose lane is in the mask but is
  predicted absent scores 0. The row ``labels`` gives the same figures for the exact labels
  (straight tangent lines against the curved true boundaries): the ceiling of any regressor of
  X.
- **Lane boundaries** (Table "lane boundary detection", the criterion of Nan et al.): a
  predicted boundary is a true positive when its horizontal distance to the true boundary is
  under the threshold on every row from the bottom of the image up to the row of the ground
  ``lookahead_m`` ahead (for straight lines: at both of those rows). Precision = TP / predicted
  boundaries; recall = TP / true boundaries. Thresholds in pixels (default 5 and 10 px), with
  their size in metres at the look-ahead in the report. Frame rate: three views per frame
  through the network, median over the frames.
- **Obstacles**: detection accuracy (the obstacle flag of a view that sees its lane), and for
  the correctly detected ones the error of the eq. 6 distance, relative and in metres, and of
  the contact row in pixels (the paper evaluates in pixels); their distributions as a
  histogram (the paper's figure "Distributions of the distance errors"). Also detection
  within ``DETECTION_RANGE_M`` (of the views that see their lane and an obstacle that near),
  false alarms (the share of obstacle-free views that report one; and of those that place it
  within ``DETECTION_RANGE_M``, where Algorithm 1's safety distance can act on it), and by range
  (``RANGE_BINS_M``; its first bin holds the vehicles beside the car) the share detected and
  the relative range error beside what half a pixel of contact row allows there
  (Stein, Mano & Shashua 2003: dZ / Z = Z dy / (f H)). The operating points give detection
  within ``DETECTION_RANGE_M`` and both false-alarm shares had the obstacle logit been
  thresholded at each of :data:`OPERATING_LOGITS` instead of 0: whether another threshold
  would meet both targets, or the head itself has to separate them better.
- **Lane points**: the error of the predicted boundary lines [px] at the bottom row and at the
  look-ahead row (where the boundary criterion measures them; rows 0 of X lie above the
  horizon, extrapolations that eq. 2-6 only use through the line), and the **heading read**:
  the slope of the middle view's eq. 5 heading on the true one (least squares through 0;
  1 reads the heading in full, the paper's network read 0.42 of it), and its bias, the
  median signed error [rad].

Where the data set has the road's ``curvature`` at the car, every figure is also given by
road (``by_road``): ``straight`` (radius over :data:`CURVE_RADIUS_M`), ``left curve`` and
``right curve``. A heading read in full over all frames can still be biased in the curves,
where the boundary labels are the tangent lines at the car and the paint bends away from them
(the read-out in a curve and what it does to the loop: docs/perception.md).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..camera import VIEWS, Camera
from ..geometry import Percept, obstacle_depth, view_geometry

#: Default thresholds of the lane-boundary criterion [px].
BOUNDARY_THRESHOLDS_PX = (5.0, 10.0)
LOOKAHEAD_M = 20.0
MAX_RANGE_M = 250.0
#: Obstacles nearer than this count for the detection rate [m].
DETECTION_RANGE_M = 60.0
#: Edges of the range bins of the range-error table [m].
RANGE_BINS_M = (0.0, 10.0, 20.0, 40.0, 60.0, 100.0, 250.0)
#: Frames on a road of a smaller radius count as in a curve (``by_road``) [m].
CURVE_RADIUS_M = 1000.0
#: Thresholds on the obstacle logit of the operating-point table (0: the network's own).
OPERATING_LOGITS = (-2.0, -1.0, 0.0, 1.0, 2.0, 3.0)


def road_class(curvature: float) -> str:
    """``straight``, ``left curve`` or ``right curve`` for the road's curvature at the car
    [1/m] (positive: to the left), with :data:`CURVE_RADIUS_M` as the limit."""
    if abs(curvature) * CURVE_RADIUS_M < 1.0:
        return "straight"
    return "left curve" if curvature > 0 else "right curve"


def ground_row(camera: Camera, distance_m: float) -> float:
    """Image row of the ground ``distance_m`` ahead of the camera on its optical axis [px]."""
    k = camera.intrinsics
    pitch = camera.extrinsics.pitch_rad
    return k.cy + k.f * math.tan(pitch + math.atan2(camera.extrinsics.height_m, distance_m))


def line_mask(x: np.ndarray, top_row: float, height: int, width: int) -> np.ndarray:
    """Pixels between the left line (p_lt, p_lb) and right line (p_rt, p_rb) of X, from row
    ``top_row`` down to the bottom; (height, width) bool. Lines join (p, 0) and (p, H - 1)."""
    if not np.isfinite(x[:4]).all():
        return np.zeros((height, width), bool)
    rows = np.arange(height, dtype=float)[:, None]
    t = rows / (height - 1.0)
    left = x[0] + (x[1] - x[0]) * t
    right = x[2] + (x[3] - x[2]) * t
    cols = np.arange(width, dtype=float)[None, :]
    return (cols >= left) & (cols <= right) & (rows >= top_row)


def free_space_mask(x: np.ndarray, lane: bool, obstacle: bool, camera: Camera,
                    max_range_m: float = MAX_RANGE_M) -> np.ndarray:
    """The free space a view's X implies (module notes), (height, width) bool."""
    k = camera.intrinsics
    if not lane:
        return np.zeros((k.height, k.width), bool)
    top = x[4] if obstacle else ground_row(camera, max_range_m)
    return line_mask(x, top, k.height, k.width)


def mask_scores(pred: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """Precision, recall and F1 (eq. 12-14) of a predicted mask against the truth."""
    tp = float(np.count_nonzero(pred & truth))
    fp = float(np.count_nonzero(pred & ~truth))
    fn = float(np.count_nonzero(~pred & truth))
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 1.0
    return precision, recall, f1


def _line_errors(pred: np.ndarray, truth: np.ndarray, top_row: float,
                 height: int) -> np.ndarray:
    """(2, 2) horizontal distances [px] of the predicted left and right boundary lines to the
    true ones, at ``top_row`` and at the bottom row (NaN where either is missing)."""
    t = np.array([top_row, height - 1.0]) / (height - 1.0)
    return np.array([np.abs(pred[a] + (pred[b] - pred[a]) * t
                            - (truth[a] + (truth[b] - truth[a]) * t))
                     for a, b in ((0, 1), (2, 3))])


def boundary_distance(pred: np.ndarray, truth: np.ndarray, top_row: float,
                      height: int) -> tuple[float, float]:
    """Largest horizontal distance [px] between predicted and true left and right boundary
    lines over the rows from ``top_row`` to the bottom (NaN where either is missing); lines
    are straight, so the largest is at one of the two rows."""
    left, right = _line_errors(pred, truth, top_row, height).max(axis=1)
    return float(left), float(right)


class _Group:
    """Running sums of one row of the tables."""

    def __init__(self, n_thresholds: int) -> None:
        self.fs = []          # (precision, recall, f1) per image
        self.fs_labels = []   # the same for the exact labels
        self.tp = np.zeros(n_thresholds)
        self.predicted = 0
        self.true = 0
        self.obs_correct = 0
        self.obs_views = 0
        self.rel, self.abs_m, self.px = [], [], []
        self.near_hits = self.near_total = 0  # obstacles within DETECTION_RANGE_M
        self.false_alarms = self.clear_views = 0
        self.near_false_alarms = 0             # ... of them placed within DETECTION_RANGE_M
        self.point_errors = []                 # px, bottom and look-ahead rows
        self.headings = []                     # (true, predicted) of the middle view [rad]
        self.ranges = []                       # (true range [m], relative error)
        self.sightings = []                    # (true range [m], detected) of every obstacle

    def summary(self, thresholds: tuple) -> dict:
        fs = np.array(self.fs) if self.fs else np.zeros((0, 3))
        fl = np.array(self.fs_labels) if self.fs_labels else np.zeros((0, 3))
        out = {"images": len(fs)}
        for j, name in enumerate(("precision", "recall", "f1")):
            out[f"free_space_{name}"] = float(fs[:, j].mean()) if len(fs) else math.nan
        out["free_space_f1_labels"] = float(fl[:, 2].mean()) if len(fl) else math.nan
        for j, thr in enumerate(thresholds):
            key = f"{thr:g}px"
            out[f"boundary_precision_{key}"] = (float(self.tp[j] / self.predicted)
                                                if self.predicted else math.nan)
            out[f"boundary_recall_{key}"] = (float(self.tp[j] / self.true)
                                             if self.true else math.nan)
        out["boundaries_predicted"], out["boundaries_true"] = self.predicted, self.true
        out["obstacle_accuracy"] = (self.obs_correct / self.obs_views if self.obs_views
                                    else math.nan)
        out["obstacles_measured"] = len(self.rel)
        for name, values in (("obstacle_rel_error", self.rel), ("obstacle_error_m", self.abs_m),
                             ("obstacle_error_px", self.px)):
            v = np.array(values)
            out[f"{name}_median"] = float(np.median(v)) if len(v) else math.nan
            out[f"{name}_p90"] = float(np.percentile(v, 90)) if len(v) else math.nan
        out["obstacle_detection_near"] = (self.near_hits / self.near_total if self.near_total
                                          else math.nan)
        out["obstacle_false_alarm_rate"] = (self.false_alarms / self.clear_views
                                            if self.clear_views else math.nan)
        out["obstacle_false_alarm_rate_near"] = (self.near_false_alarms / self.clear_views
                                                 if self.clear_views else math.nan)
        out["lane_point_error_px_median"] = (float(np.median(self.point_errors))
                                             if self.point_errors else math.nan)
        h = np.array(self.headings) if self.headings else np.zeros((0, 2))
        out["heading_read_slope"] = (float(h[:, 0] @ h[:, 1] / (h[:, 0] @ h[:, 0]))
                                     if len(h) and h[:, 0] @ h[:, 0] > 0 else math.nan)
        out["heading_error_rad_median"] = (float(np.median(np.abs(h[:, 1] - h[:, 0])))
                                           if len(h) else math.nan)
        out["heading_bias_rad_median"] = (float(np.median(h[:, 1] - h[:, 0])) if len(h)
                                          else math.nan)
        out["headings"] = len(h)
        return out

    def range_table(self, focal_px: float, height_m: float) -> list[dict]:
        """Per range bin: the share of the obstacles detected, and the median relative range
        error of the detections, with the half-pixel floor."""
        r = np.array(self.ranges) if self.ranges else np.zeros((0, 2))
        seen = np.array(self.sightings) if self.sightings else np.zeros((0, 2))
        rows = []
        for lo, hi in zip(RANGE_BINS_M[:-1], RANGE_BINS_M[1:]):
            sel = (r[:, 0] >= lo) & (r[:, 0] < hi) if len(r) else np.zeros(0, bool)
            there = (seen[:, 0] >= lo) & (seen[:, 0] < hi) if len(seen) else np.zeros(0, bool)
            mid = 0.5 * (lo + hi)
            rows.append({"range_m": [lo, hi], "obstacles": int(there.sum()),
                         "detection_rate": float(seen[there, 1].mean()) if there.any()
                         else math.nan,
                         "detections": int(sel.sum()),
                         "rel_error_median": float(np.median(r[sel, 1])) if sel.any()
                         else math.nan,
                         "half_pixel_floor_at_middle": mid * 0.5 / (focal_px * height_m)})
        return rows


def evaluate_perception(recording, model, thresholds: tuple = BOUNDARY_THRESHOLDS_PX,
                        lookahead_m: float = LOOKAHEAD_M, max_range_m: float = MAX_RANGE_M,
                        samples_per_class: int = 3, progress: bool = True
                        ) -> tuple[dict, list]:
    """Evaluate ``model`` (a :class:`~hybrid_drive.models.perception_cnn.PerceptionModel`) on
    a labelled data set with masks.

    Returns
    -------
    report : dict
        ``by_scene_class`` and ``by_condition`` (row name -> figures), ``overall``,
        ``frame_rate_fps`` (median), ``frame_ms_median``, the criterion's settings, and
        ``errors`` (per-obstacle relative errors by scene class, for the histogram).
    samples : list of (str, numpy.ndarray)
        ``samples_per_class`` frames of each scene class, spread over the data set, drawn with
        :func:`draw_prediction` (three views side by side).
    """
    from tqdm import tqdm

    from ..dataset import DatasetError
    from ..dataset.format import MASK_COLUMNS
    from ..models.perception_cnn import outputs_to_percepts

    if len(recording) == 0:
        raise DatasetError(f"{recording.root} has no frames to evaluate")
    if not recording.labelled:
        raise DatasetError(f"{recording.root} has no labels to evaluate against")
    if MASK_COLUMNS[0] not in recording.table:
        raise DatasetError(f"{recording.root} has no free-space masks to evaluate against")
    rig = recording.rig
    cams = rig.cameras
    height = rig.image_size[1]
    top_rows = [ground_row(c, lookahead_m) for c in cams]
    groups: dict[tuple[str, str], _Group] = defaultdict(lambda: _Group(len(thresholds)))
    table = recording.table
    times, samples = [], []
    errors_by_class = defaultdict(list)
    scores = []  # (obstacle logit, lane reported, placed within range, near, clear) per view
    classes = table.get("scene_class", np.array(["all"] * len(recording)))
    augmented = table.get("augmented", np.zeros(len(recording), dtype=bool))
    chosen = set()
    for name in sorted(set(map(str, classes))):
        idx = np.flatnonzero(np.asarray(classes).astype(str) == name)
        chosen.update(idx[np.linspace(0, len(idx) - 1, min(samples_per_class, len(idx)))
                          .astype(int)].tolist() if samples_per_class > 0 else [])
    for f in tqdm(range(len(recording)), desc="evaluating", unit="frame", disable=not progress):
        images = recording.images(f)
        t0 = time.perf_counter()
        kappa = float(table["curvature"][f]) if "curvature" in table else 0.0
        out = model.outputs(images, curvature=kappa)
        times.append(time.perf_counter() - t0)
        pred = outputs_to_percepts(out, model.arch)[0]
        x, lane, obstacle = recording.labels(f)
        masks = recording.masks(f).astype(bool)
        if f in chosen:
            sheet = np.hstack([draw_prediction(images[v], Percept(x, lane, obstacle), pred, v)
                               for v in range(len(VIEWS))])
            samples.append((f"{classes[f]}_{f:06d}", sheet))
        keys = [("overall", "all")]
        for col in ("scene_class", "condition"):
            if col in table:
                keys.append((col, str(table[col][f])))
        if "curvature" in table and np.isfinite(table["curvature"][f]):
            keys.append(("road", road_class(float(table["curvature"][f]))))
        frame_rows = [groups[k] for k in keys]
        pose = "recovery view" if bool(augmented[f]) else "driven"
        for v in range(len(VIEWS)):
            cam = cams[v]
            rows = frame_rows + [groups[("view", VIEWS[v])], groups[("pose", pose)]]
            if lane[v] and masks[v].any():
                pm = free_space_mask(pred.x[v], bool(pred.lane[v]), bool(pred.obstacle[v]), cam,
                                     max_range_m)
                lm = free_space_mask(x[v], True, bool(obstacle[v]), cam, max_range_m)
                s_pred, s_lab = mask_scores(pm, masks[v]), mask_scores(lm, masks[v])
                for g in rows:
                    g.fs.append(s_pred)
                    g.fs_labels.append(s_lab)
            n_true = 2 * int(lane[v])
            n_pred = 2 * int(pred.lane[v])
            hits = np.zeros(len(thresholds))
            if lane[v] and pred.lane[v]:
                d = boundary_distance(pred.x[v], x[v], top_rows[v], height)
                hits = np.array([sum(di < thr for di in d) for thr in thresholds], float)
                errs = point_errors(pred.x[v], x[v], top_rows[v], height)
                for g in rows:
                    g.point_errors.extend(errs)
            if v == 1 and lane[v] and pred.lane[v]:
                h_true = view_geometry(cam, x[v], False, 0.0)
                h_pred = view_geometry(cam, pred.x[v], False, 0.0)
                pair = (np.nanmean([h_true.heading_left, h_true.heading_right]),
                        np.nanmean([h_pred.heading_left, h_pred.heading_right]))
                if np.isfinite(pair).all():
                    for g in rows:
                        g.headings.append(pair)
            for g in rows:
                g.true += n_true
                g.predicted += n_pred
                g.tp += hits
            if lane[v]:
                correct = bool(pred.obstacle[v]) == bool(obstacle[v])
                measured = bool(pred.obstacle[v]) and bool(obstacle[v])
                o_true = obstacle_depth(cam, x[v, 4]) if obstacle[v] else math.inf
                near = bool(obstacle[v]) and o_true <= DETECTION_RANGE_M
                false_alarm = not obstacle[v] and bool(pred.obstacle[v])
                # the network's contact row (the percept's, where it reports an obstacle)
                placed_near = obstacle_depth(cam, float(out[v, 4])) <= DETECTION_RANGE_M
                near_false_alarm = false_alarm and placed_near
                for g in rows:
                    g.near_total += int(near)
                    g.near_hits += int(near and bool(pred.obstacle[v]))
                    g.clear_views += int(not obstacle[v])
                    g.false_alarms += int(false_alarm)
                    g.near_false_alarms += int(near_false_alarm)
                if obstacle[v]:
                    rows[0].sightings.append((o_true, float(bool(pred.obstacle[v]))))
                scores.append((float(out[v, 6]), bool(pred.lane[v]), placed_near, near,
                               not obstacle[v]))
                if measured:
                    o_pred = obstacle_depth(cam, pred.x[v, 4])
                    rel = abs(o_pred - o_true) / o_true if math.isfinite(o_pred) else math.inf
                    err = (rel, abs(o_pred - o_true), abs(pred.x[v, 4] - x[v, 4]))
                    errors_by_class[dict(keys).get("scene_class", "all")].append(rel)
                    rows[0].ranges.append((o_true, rel))
                for g in rows:
                    g.obs_views += 1
                    g.obs_correct += int(correct)
                    if measured:
                        g.rel.append(err[0])
                        g.abs_m.append(err[1])
                        g.px.append(err[2])
    frame_s = float(np.median(times))
    report = {"frames": len(recording), "views": list(VIEWS),
              "boundary_thresholds_px": list(thresholds), "lookahead_m": lookahead_m,
              "boundary_thresholds_m_at_lookahead": [
                  round(thr * lookahead_m / cams[1].intrinsics.f, 3) for thr in thresholds],
              "boundary_thresholds_m_at_bottom_row": [
                  round(thr * cams[1].extrinsics.height_m / (height - 1 - cams[1].intrinsics.cy),
                        3) for thr in thresholds],
              "max_range_m": max_range_m, "frame_ms_median": 1e3 * frame_s,
              "frame_rate_fps": 1.0 / frame_s if frame_s > 0 else math.inf,
              "overall": groups[("overall", "all")].summary(thresholds)}
    for col in ("scene_class", "condition", "view", "pose", "road"):
        rows = {k[1]: g.summary(thresholds) for k, g in sorted(groups.items()) if k[0] == col}
        report[f"by_{col}"] = rows
    report["errors"] = {k: [float(e) for e in v] for k, v in errors_by_class.items()}
    report["range_errors"] = groups[("overall", "all")].range_table(
        cams[1].intrinsics.f, cams[1].extrinsics.height_m)
    report["obstacle_operating_points"] = operating_points(scores)
    return report, samples


def operating_points(scores: list, logits: tuple = OPERATING_LOGITS) -> list[dict]:
    """Detection within range and false alarms at each threshold of the obstacle logit.

    Parameters
    ----------
    scores : list of (float, bool, bool, bool, bool)
        Per view that sees its lane: the obstacle logit, the lane reported, the contact row
        placed within :data:`DETECTION_RANGE_M`, a true obstacle that near, no true obstacle.

    Returns
    -------
    list of dict
        ``logit``, ``detection_near``, ``false_alarm_rate``, ``false_alarm_rate_near`` (shares;
        NaN where no view counts).
    """
    a = np.array(scores, dtype=float).reshape(-1, 5)
    logit, lane, placed_near = a[:, 0], a[:, 1] > 0, a[:, 2] > 0
    near, clear = a[:, 3] > 0, a[:, 4] > 0

    def share(hit, among):
        return float(hit[among].mean()) if among.any() else math.nan

    rows = []
    for thr in logits:
        reported = lane & (logit > thr)
        rows.append({"logit": thr, "detection_near": share(reported, near),
                     "false_alarm_rate": share(reported, clear),
                     "false_alarm_rate_near": share(reported & placed_near, clear)})
    return rows


def point_errors(pred: np.ndarray, truth: np.ndarray, top_row: float,
                 height: int) -> list[float]:
    """Horizontal errors [px] of the predicted left and right boundary lines at the bottom
    row and at ``top_row`` (the look-ahead row)."""
    return _line_errors(pred, truth, top_row, height).ravel().tolist()


def markdown_tables(report: dict) -> str:
    """The paper's tables (free space; lane boundaries and frame rate; obstacles) as Markdown."""
    thr = [f"{t:g}px" for t in report["boundary_thresholds_px"]]
    thr_m = report["boundary_thresholds_m_at_lookahead"]
    lines = [f"Perception on {report['frames']} frames ({', '.join(report['views'])} views); "
             f"frame rate {report['frame_rate_fps']:.0f} frames/s "
             f"({report['frame_ms_median']:.1f} ms for three views, median).", ""]

    def pct(v: float) -> str:
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.2f}"

    sections = [("Free space (eq. 12-14, mean over images) [%]",
                 ["free_space_precision", "free_space_recall", "free_space_f1",
                  "free_space_f1_labels"],
                 ["precision", "recall", "F1", "F1 of the exact labels"]),
                ("Lane boundaries [%] (true positive: within the threshold from the bottom row "
                 f"to {report['lookahead_m']:g} m ahead; {thr[0]} = {thr_m[0]} m, "
                 f"{thr[-1]} = {thr_m[-1]} m there)",
                 [f"boundary_{m}_{t}" for t in thr for m in ("precision", "recall")],
                 [f"{m} at {t}" for t in thr for m in ("precision", "recall")]),
                ("Obstacles", ["obstacle_accuracy", "obstacle_detection_near",
                               "obstacle_false_alarm_rate", "obstacle_false_alarm_rate_near",
                               "obstacle_rel_error_median", "obstacle_rel_error_p90"],
                 ["detection accuracy [%]", f"detected within {DETECTION_RANGE_M:g} m [%]",
                  "false alarms [%]", f"false alarms within {DETECTION_RANGE_M:g} m [%]",
                  "median distance error [%]", "90th pct distance error [%]"])]
    for title, keys, names in sections:
        lines += [f"**{title}**", "", "| rows | " + " | ".join(names) + " |",
                  "|---|" + "---|" * len(names)]
        for group in ("by_scene_class", "by_condition", "by_view", "by_pose", "by_road"):
            for name, row in report.get(group, {}).items():
                lines.append(f"| {name} | " + " | ".join(pct(row[k]) for k in keys) + " |")
        lines.append("| **all** | " + " | ".join(pct(report["overall"][k]) for k in keys) + " |")
        lines.append("")
    extra = report["overall"]
    lines.append(f"Obstacle errors over {extra['obstacles_measured']} detections: median "
                 f"{extra['obstacle_error_m_median']:.2f} m, "
                 f"{extra['obstacle_error_px_median']:.2f} px of the contact row.")
    lines.append("")
    lines.append(f"Lane points: median error {extra['lane_point_error_px_median']:.2f} px "
                 f"(boundary lines at the bottom row and {report['lookahead_m']:g} m ahead); "
                 f"heading read at {extra['heading_read_slope']:.3f} of the true one (median "
                 f"error {extra['heading_error_rad_median']:.4f} rad).")
    if report.get("by_road"):
        lines += ["", f"**Lane points and heading by road** (curves: radius under "
                  f"{CURVE_RADIUS_M:g} m at the car; heading of the middle view by eq. 5)", "",
                  "| road | middle views | median lane-point error [px] | heading read | "
                  "heading bias [rad] | median heading error [rad] |", "|---|---|---|---|---|---|"]
        for name, row in report["by_road"].items():
            lines.append(f"| {name} | {row['headings']} | "
                         f"{row['lane_point_error_px_median']:.2f} | "
                         f"{row['heading_read_slope']:.3f} | "
                         f"{row['heading_bias_rad_median']:+.4f} | "
                         f"{row['heading_error_rad_median']:.4f} |")
    if report.get("range_errors"):
        lines += ["", "**Obstacles by range** (true obstacles in views that see their lane, the "
                  "share detected; median relative range error of the detections; floor: half "
                  "a pixel of contact row at the bin's middle; 0-10 m holds the vehicles beside "
                  "the car, contact row clipped to the visible ground)", "",
                  "| range [m] | obstacles | detected [%] | detections | median error [%] | "
                  "half-pixel floor [%] |", "|---|---|---|---|---|---|"]
        for r in report["range_errors"]:
            lines.append(f"| {r['range_m'][0]:g}-{r['range_m'][1]:g} | {r['obstacles']} | "
                         f"{pct(r['detection_rate'])} | {r['detections']} | "
                         f"{pct(r['rel_error_median'])} | "
                         f"{pct(r['half_pixel_floor_at_middle'])} |")
    if report.get("obstacle_operating_points"):
        lines += ["", "**Obstacle operating points** (the obstacle logit thresholded at each "
                  "value; 0 is the network's own)", "",
                  f"| threshold | detected within {DETECTION_RANGE_M:g} m [%] | false alarms [%] "
                  f"| false alarms within {DETECTION_RANGE_M:g} m [%] |", "|---|---|---|---|"]
        for r in report["obstacle_operating_points"]:
            lines.append(f"| {r['logit']:+g} | {pct(r['detection_near'])} | "
                         f"{pct(r['false_alarm_rate'])} | {pct(r['false_alarm_rate_near'])} |")
    return "\n".join(lines) + "\n"


def write_report(report: dict, out: Path, samples: list | None = None) -> list[Path]:
    """Write ``perception.json``, ``perception.md`` and ``obstacle_errors.png`` into ``out``
    (and the sample sheets ``samples`` = [(name, bgr image)]), each through a temporary name.

    Returns
    -------
    list of Path
        The files written.
    """
    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def put(name: str, write) -> None:
        final = out / name
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.with_name(f".{final.stem}.tmp{final.suffix}")
        write(tmp)
        os.replace(tmp, final)
        written.append(final)

    public = {k: v for k, v in report.items() if k != "errors"}
    put("perception.json", lambda p: p.write_text(json.dumps(public, indent=2) + "\n"))
    put("perception.md", lambda p: p.write_text(markdown_tables(report)))

    def histogram(path: Path) -> None:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        bins = np.linspace(0, 20, 41)
        for name, errs in sorted(report["errors"].items()):
            e = 100 * np.minimum(np.array(errs), 0.2)
            if len(e):
                ax.hist(e, bins=bins, histtype="step", density=True, label=f"{name} ({len(e)})")
        ax.set_xlabel("obstacle distance error [% of the distance] (last bin: 20 % or more)")
        ax.set_ylabel("density")
        ax.set_title("Distributions of the distance errors")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(path, dpi=110, format="png")
        plt.close(fig)

    put("obstacle_errors.png", histogram)
    for name, image in samples or []:
        def write_png(path: Path, image=image) -> None:
            if not cv2.imwrite(str(path), image):
                raise OSError(f"cannot write {path}")
        put(f"samples/{name}.png", write_png)
    return written


def draw_prediction(image: np.ndarray, truth, pred, view: int) -> np.ndarray:
    """One view with the true labels (:func:`~hybrid_drive.dataset.show.draw_labels`: left
    red, right green, obstacle magenta) and the predicted boundaries and obstacle row in
    yellow, below the horizon."""
    import cv2

    from ..dataset.show import draw_labels

    out = draw_labels(image, truth.x[view], bool(truth.lane[view]), bool(truth.obstacle[view]))
    height, width = image.shape[:2]
    x = pred.x[view]
    if pred.lane[view] and np.isfinite(x[:4]).all():
        top = height // 2
        for a, b in ((0, 1), (2, 3)):
            pts = [(x[a] + (x[b] - x[a]) * r / (height - 1.0), r) for r in (top, height - 1)]
            cv2.line(out, tuple(int(round(16 * c)) for c in pts[0]),
                     tuple(int(round(16 * c)) for c in pts[1]), (0, 255, 255), 1, cv2.LINE_AA,
                     shift=4)
        if pred.obstacle[view]:
            r = int(round(x[4]))
            cv2.line(out, (0, r), (width - 1, r), (0, 255, 255), 1)
    cv2.putText(out, "predicted: yellow", (8, height - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                (0, 255, 255), 1, cv2.LINE_AA)
    return out
