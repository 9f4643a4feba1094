"""``hybrid-drive dataset show``: the three views of a frame with their labels drawn over them."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from ..camera import VIEWS
from ..geometry import P_LB, P_LT, P_O, P_RB, P_RT
from .format import Recording

_LEFT, _RIGHT, _OBSTACLE, _FREE = (0, 0, 255), (0, 255, 0), (255, 0, 255), (255, 160, 0)


def _x_at(top: float, bottom: float, row: float, height: int) -> float:
    return top + (bottom - top) * row / (height - 1.0)


def draw_labels(image: np.ndarray, x: np.ndarray, lane: bool, obstacle: bool,
                mask: np.ndarray | None = None) -> np.ndarray:
    """One view with its labels: left boundary red, right green, obstacle row magenta, free
    space tinted blue. Lines are drawn below the horizon only (where they lie on the road)."""
    out = image.copy()
    height = image.shape[0]
    if mask is not None:
        tint = out.copy()
        tint[mask.astype(bool)] = _FREE
        cv2.addWeighted(tint, 0.3, out, 0.7, 0.0, dst=out)
    if not lane or not np.isfinite(x[:4]).all():
        cv2.putText(out, "no lane" if not lane else "no reading", (8, 20),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1, cv2.LINE_AA)
        return out
    top_row = float(np.clip(np.ceil(x[P_O]) if not obstacle else x[P_O], 0, height - 1))
    horizon = int(np.ceil(x[P_O])) if not obstacle else None
    start = horizon if horizon is not None else int(round(top_row))
    for (t, b), colour in (((x[P_LT], x[P_LB]), _LEFT), ((x[P_RT], x[P_RB]), _RIGHT)):
        p0 = (int(round(_x_at(t, b, start, height) * 16)), start * 16)
        p1 = (int(round(b * 16)), (height - 1) * 16)
        cv2.line(out, p0, p1, colour, 1, cv2.LINE_AA, shift=4)
    if obstacle:
        row = float(x[P_O])
        a, b = _x_at(x[P_LT], x[P_LB], row, height), _x_at(x[P_RT], x[P_RB], row, height)
        cv2.line(out, (int(round(a * 16)), int(round(row * 16))),
                 (int(round(b * 16)), int(round(row * 16))), _OBSTACLE, 2, cv2.LINE_AA, shift=4)
    return out


def show_frame(recording: Recording, index: int, out: Path) -> None:
    """Write the three labelled views of frame ``index`` side by side to the PNG ``out``."""
    if not 0 <= index < len(recording):
        raise IndexError(f"--index {index} is out of range: the data set has {len(recording)} "
                         f"frames (0 .. {len(recording) - 1})")
    x, lane, obstacle = recording.labels(index)
    row = recording.row(index)
    text = f"frame {index}"
    for key in ("scene_class", "condition"):
        if key in row:
            text += f"  {row[key]}"
    if row.get("augmented"):
        text += "  recovery view"
    _write_sheet(recording.images(index), x, lane, obstacle, recording.masks(index), text, out)


def show_scene(scene, rig, scenery, out: Path, caption: str = "") -> None:
    """Render a simulator scene's three views and write them with their exact labels."""
    from ..sim.labels import exact_labels, free_space_masks
    from ..sim.render import Renderer

    percept = exact_labels(scene, rig)
    images = Renderer(rig, scenery).render(scene, np.random.default_rng(0))
    masks = free_space_masks(scene, rig)
    _write_sheet(images, percept.x, percept.lane, percept.obstacle, masks, caption, out)


def _write_sheet(images: np.ndarray, x: np.ndarray, lane: np.ndarray, obstacle: np.ndarray,
                 masks: np.ndarray | None, text: str, out: Path) -> None:
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise ValueError(f"--out {out} must be a .png file")
    views = [draw_labels(images[i], x[i], bool(lane[i]), bool(obstacle[i]),
                         None if masks is None else masks[i]) for i in range(3)]
    width = images.shape[2]
    caption = np.full((22, 3 * width, 3), 32, dtype=np.uint8)
    cv2.putText(caption, f"{text}  |  " + "   ".join(VIEWS), (6, 15), cv2.FONT_HERSHEY_SIMPLEX,
                0.45, (230, 230, 230), 1, cv2.LINE_AA)
    sheet = np.concatenate([caption, np.concatenate(views, axis=1)], axis=0)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.png")
    if not cv2.imwrite(str(tmp), sheet):
        raise OSError(f"cannot write {out}")
    os.replace(tmp, out)
