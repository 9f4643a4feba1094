"""A torch ``Dataset`` over a data set or a user's recording (:mod:`hybrid_drive.dataset.format`).

Importing this module imports torch.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from ..camera import VIEWS
from .format import Recording, open_dataset


class RoadVehicleDataset(Dataset):
    """Frames or single views of a validated data set, as tensors.

    Parameters
    ----------
    root : Path or Recording
        A data-set folder (validated by :func:`~hybrid_drive.dataset.format.open_dataset`) or
        an already opened recording.
    items : {"frames", "views"}
        ``frames``: one item per frame with all three views; ``views``: one item per image
        (``3 x frames`` items, view-major within a frame), for a network per view or a shared
        one with a view input.
    views : tuple of str, optional
        Only these views (``items="views"``), e.g. ``("middle",)`` for the middle camera's CNN.
    transform : callable, optional
        Applied to each item's dict before it is returned (augmentation).

    Notes
    -----
    An item is a dict: ``image`` float32 (3, H, W) RGB in [0, 1] (or (V, 3, H, W) for frames),
    ``x`` float32 (5,) or (3, 5) labels [px], ``lane`` and ``obstacle`` bool, ``view`` (index
    in left/middle/right), ``index`` (frame), and, when recorded, ``mask`` uint8 (H, W) or
    (3, H, W).
    """

    def __init__(self, root, items: str = "frames", views: tuple[str, ...] | None = None,
                 transform: Callable[[dict], dict] | None = None) -> None:
        if items not in ("frames", "views"):
            raise ValueError(f"items must be 'frames' or 'views', got {items!r}")
        self.recording = root if isinstance(root, Recording) else open_dataset(Path(root))
        self.items = items
        views = tuple(views) if views is not None else VIEWS
        unknown = [v for v in views if v not in VIEWS]
        if unknown:
            raise ValueError(f"unknown view(s) {unknown}; choose from {VIEWS}")
        self.view_indices = [VIEWS.index(v) for v in views]
        self.transform = transform

    def __len__(self) -> int:
        n = len(self.recording)
        return n if self.items == "frames" else n * len(self.view_indices)

    @staticmethod
    def _to_tensor(bgr: np.ndarray) -> torch.Tensor:
        rgb = np.ascontiguousarray(bgr[..., ::-1])
        return torch.from_numpy(rgb).permute(*range(rgb.ndim - 3), -1, -3, -2).float() / 255.0

    def __getitem__(self, i: int) -> dict:
        if not 0 <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} items")
        rec = self.recording
        if self.items == "frames":
            frame, views = i, self.view_indices
        else:
            frame, k = divmod(i, len(self.view_indices))
            views = [self.view_indices[k]]
        images = rec.images(frame)[views]
        x, lane, obstacle = rec.labels(frame)
        masks = rec.masks(frame)
        item = {"image": self._to_tensor(images), "x": torch.from_numpy(x[views]).float(),
                "lane": torch.from_numpy(lane[views]),
                "obstacle": torch.from_numpy(obstacle[views]),
                "view": torch.tensor(views), "index": frame}
        if masks is not None:
            item["mask"] = torch.from_numpy(masks[views])
        if self.items == "views":
            item = {k: (v[0] if isinstance(v, torch.Tensor) and v.ndim >= 1 else v)
                    for k, v in item.items()}
        return self.transform(item) if self.transform else item
