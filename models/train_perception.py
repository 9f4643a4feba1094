"""``hybrid-drive train perception``: the perception CNN trained on an RVD-like data set.

Data: every image of the data set (three per frame) with its exact X and presence flags; the
frames of a share of the drives (``validation_fraction``, whole sequences, so that no
validation frame has a near-copy in training) are held out for validation. All images are
decoded once into memory (uint8).

Two networks (``arch``): the row-anchor network (:mod:`.row_anchor_cnn`, the default) and the
paper's regression network (:class:`~.perception_cnn.PerceptionNet`). The row-anchor network
is trained on the images averaged down to its 160 x 120 input when they are loaded (a
quarter of the memory: 12,000 frames take 2.1 GB), so the viewpoint transformation below,
which warps full-size images, is not applied to it; its off-lane poses come from the data set
(``dataset generate``'s recovery views and perturbed poses, rendered exactly, and the
closed-loop frames of ``train perception-loop``).

Augmentation (sec. V-A-1 and photometric), drawn per image from the loop's seeded generator:

- viewpoint transformation (paper network only;
  :func:`~hybrid_drive.augment.viewpoint_transform`): with probability ``viewpoint_p``
  the camera is moved sideways by up to ``viewpoint_lateral_m`` and yawed by up to
  ``viewpoint_yaw_rad``; image and labels go through the ground homography (on top of the
  recovery views the data set already holds);
- photometric: brightness gain, contrast about the mean, per-channel gain and Gaussian noise;
- blank views (row-anchor network): with probability ``blank_p`` an image is replaced by a
  black, white, uniform-grey or uniform-noise one labelled "no lane, no obstacle", so that
  the network reports a camera that sees nothing as one (its confidence, not a lane it
  invents).

Precision: with ``precision="bf16"`` (the default ``"auto"`` picks it where oneDNN has
bfloat16 kernels, e.g. AMX or AVX512-BF16 CPUs) the forward pass runs under
``torch.autocast`` in bfloat16; the weights, the optimiser, the anchors and the loss stay in
float32, and the weights are saved as always (:func:`~.perception_cnn.save_weights`: float16
on disk, loaded as float32). On this project's AMX machine a step with its augmentation takes
100 images per second in bfloat16 against 58 in float32 (docs/decisions.md).

Loss of the row-anchor network: :func:`~.row_anchor_cnn.row_anchor_loss`. Loss of the
paper's network: Huber loss of the lane points in units of ``lane_scale_px`` where the lane
is seen, Huber
loss of log(p_o - horizon) in units of ``obstacle_scale`` (a relative distance error) where an
obstacle is, and binary cross-entropy of the two presence logits. Adam with a cosine learning
rate over the batches of all epochs or the time budget, whichever runs out first
(:func:`~hybrid_drive.models.fitting.fit`: on a machine too slow for all epochs the decay
follows the clock and still completes); ``fit`` also does validation, early stopping and the
checkpoint.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from hybrid_drive._checks import require_int_at_least, require_non_negative, require_positive
from hybrid_drive.camera import VIEWS

from .fitting import cosine_factor, fit
from .perception_cnn import (Architecture, PerceptionError, bf16_kernels, bgr_to_input,
                             build_network, downsample, encode_targets, load_perception,
                             save_weights)
from .settings import ANCHOR_KINDS, ARCHITECTURES, PRECISIONS


#: Weight of the presence terms (their cross-entropy is about 100 times smaller than the
#: regression terms at the start; unweighted, the presence heads stayed at the prior).
PRESENCE_WEIGHT = 50.0

def resolve_precision(precision: str) -> str:
    """``"bf16"`` or ``"fp32"``: ``"auto"`` is bf16 where oneDNN has bfloat16 kernels."""
    if precision != "auto":
        return precision
    return "bf16" if bf16_kernels() else "fp32"


@dataclass(frozen=True)
class PerceptionTrainSettings:
    """Settings of :func:`train_perception` (saved beside the weights).

    Attributes
    ----------
    arch : {"rows", "paper"}
        The row-anchor network or the paper's regression network (module notes).
    anchors : {"paint", "tangent"}
        What the row-anchor network's anchors are trained on: the painted boundaries (needs
        the data set's ``curvature`` column) or the labels' tangent lines
        (:mod:`.row_anchor_cnn`); the paper's network ignores it.
    epochs, batch_size, patience : int
    learning_rate : float
        Peak Adam learning rate (cosine decay to 5 %, set before every batch, over the
        batches of ``epochs`` or the ``max_minutes``, whichever runs out first).
    max_minutes : float
        Wall-clock budget of the training loop [min] (data loading not included): where it
        runs out first, the decay follows the clock and the last epoch ends early.
    validation_fraction : float
        Share of the drives (sequences) held out.
    shared : bool
        One network with a view input, or one per view (paper network).
    bottleneck : int
        Channels of the projection before the first fully connected layer (paper network).
    viewpoint_p : float
        Probability of a viewpoint transformation per image (paper network).
    viewpoint_lateral_m, viewpoint_yaw_rad : float
        Largest sideways shift [m] and yaw [rad] of that transformation.
    brightness, contrast, colour : float
        Largest relative change of each.
    noise_grey : float
        Largest standard deviation of the added noise [grey levels].
    blank_p : float
        Probability that an image is replaced by a blank one without lane (row-anchor
        network).
    lane_scale_px, obstacle_scale : float
        Error units of the loss: pixels of a lane point, relative obstacle distance.
    obstacle_weight : float
        Weight of the obstacle's terms (contact row and presence) in the row-anchor
        network's loss, the lanes' being 1.
    precision : str
        ``"auto"``, ``"bf16"`` or ``"fp32"`` of the forward pass (module notes).
    seed : int
    """

    arch: str = "rows"
    anchors: str = "paint"
    epochs: int = 4
    batch_size: int = 16
    patience: int = 3
    learning_rate: float = 1e-3
    max_minutes: float = 27.0
    validation_fraction: float = 0.08
    shared: bool = True
    bottleneck: int = 8
    viewpoint_p: float = 0.3
    viewpoint_lateral_m: float = 0.4
    viewpoint_yaw_rad: float = 0.05
    brightness: float = 0.3
    contrast: float = 0.3
    colour: float = 0.1
    noise_grey: float = 6.0
    blank_p: float = 0.03
    lane_scale_px: float = 2.0
    obstacle_scale: float = 0.03
    obstacle_weight: float = 1.0
    precision: str = "auto"
    seed: int = 0

    def __post_init__(self) -> None:
        if self.arch not in ARCHITECTURES:
            raise ValueError(f"arch must be one of {ARCHITECTURES}, got {self.arch!r}")
        if self.anchors not in ANCHOR_KINDS:
            raise ValueError(f"anchors must be one of {ANCHOR_KINDS}, got {self.anchors!r}")
        require_int_at_least(self, ("epochs", "batch_size", "patience", "bottleneck"), 1)
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        require_int_at_least(self, ("seed",), 0)
        require_positive(self, ("learning_rate", "max_minutes", "lane_scale_px",
                                "obstacle_scale", "obstacle_weight"), "")
        require_non_negative(self, ("viewpoint_lateral_m", "viewpoint_yaw_rad", "brightness",
                                    "contrast", "colour", "noise_grey"), "")
        for name in ("validation_fraction", "viewpoint_p", "blank_p"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value < 1.0):
                raise ValueError(f"{name} must be in [0, 1), got {value!r}")


@dataclass
class ImageSet:
    """Decoded images and labels of a data set, one item per (frame, view).

    Attributes
    ----------
    images : numpy.ndarray
        (n, H, W, 3) uint8 BGR.
    x : numpy.ndarray
        (n, 5) labels [px] (NaN where the lane is not seen).
    lane, obstacle : numpy.ndarray
        (n,) bool.
    views : numpy.ndarray
        (n,) view index.
    frames : numpy.ndarray
        (n,) frame index in the data set.
    curvature : numpy.ndarray
        (n,) the road's curvature at the car [1/m] (NaN where the data set has none).
    """

    images: np.ndarray
    x: np.ndarray
    lane: np.ndarray
    obstacle: np.ndarray
    views: np.ndarray
    frames: np.ndarray
    curvature: np.ndarray

    def __len__(self) -> int:
        return len(self.views)

    def subset(self, idx: np.ndarray) -> "ImageSet":
        """The items ``idx``."""
        return ImageSet(*(getattr(self, f)[idx] for f in _FIELDS))

_FIELDS = ("images", "x", "lane", "obstacle", "views", "frames", "curvature")


def load_images(parts: list, progress: bool = True, stride: int = 1) -> ImageSet:
    """Decode the images of data sets' frames into memory, one set after another, averaged
    over ``stride`` x ``stride`` blocks (the network's input size).

    ``parts`` is a list of (opened data set, frame indices or None for all of them); each
    item's ``frames`` stay its own set's indices. The images go into one array allocated at
    the outset, so that no image is ever held twice (an array per set, joined afterwards,
    holds each twice while they are joined).
    """
    from tqdm import tqdm

    parts = [(recording, np.arange(len(recording)) if frames is None else np.asarray(frames))
             for recording, frames in parts]
    width, height = parts[0][0].rig.image_size
    n = sum(len(frames) for _, frames in parts) * len(VIEWS)
    images = np.empty((n, height // stride, width // stride, 3), np.uint8)
    x = np.empty((n, 5))
    lane = np.empty(n, bool)
    obstacle = np.empty(n, bool)
    frame_of, kappa = [], []
    k = 0
    for recording, frames in parts:
        for f in tqdm(frames.tolist(), desc="loading images", unit="frame",
                      disable=not progress):
            views = recording.images(f)
            images[3 * k:3 * k + 3] = downsample(views, stride) if stride != 1 else views
            xf, lf, of = recording.labels(f)
            x[3 * k:3 * k + 3], lane[3 * k:3 * k + 3], obstacle[3 * k:3 * k + 3] = xf, lf, of
            k += 1
        table = recording.table
        frame_of.append(frames)
        kappa.append(np.asarray(table["curvature"], float)[frames] if "curvature" in table
                     else np.full(len(frames), np.nan))
    frames, kappa = np.concatenate(frame_of), np.concatenate(kappa)
    return ImageSet(images, x, lane, obstacle, np.tile(np.arange(len(VIEWS)), len(frames)),
                    np.repeat(frames, len(VIEWS)), np.repeat(kappa, len(VIEWS)))


def augment_batch(batch: ImageSet, rig, arch: Architecture, settings: PerceptionTrainSettings,
                  rng: np.random.Generator) -> tuple[torch.Tensor, np.ndarray]:
    """Augmented images as the network's input and their labels (see the module notes)."""
    from hybrid_drive.augment import displaced_camera, viewpoint_transform

    x = batch.x.copy()
    if arch.kind == "rows":  # bgr_to_input makes its own copy: the batch stays as it was
        return photometric(bgr_to_input(batch.images), settings, rng), x
    images = batch.images.copy()  # the viewpoint transform writes into it
    for i in np.flatnonzero(rng.random(len(batch)) < settings.viewpoint_p):
        camera = rig.cameras[int(batch.views[i])]
        target = displaced_camera(camera, rng.uniform(-1, 1) * settings.viewpoint_lateral_m,
                                  rng.uniform(-1, 1) * settings.viewpoint_yaw_rad)
        images[i], xt, _ = viewpoint_transform(images[i], x[i], bool(batch.obstacle[i]),
                                               camera, target)
        if batch.lane[i]:
            x[i] = xt
    return photometric(bgr_to_input(images), settings, rng), x


def photometric(t: torch.Tensor, settings: PerceptionTrainSettings,
                rng: np.random.Generator) -> torch.Tensor:
    """Brightness, contrast, colour and noise drawn per image (module notes)."""
    n = len(t)
    gain = 1.0 + settings.brightness * torch.from_numpy(rng.uniform(-1, 1, (n, 1, 1, 1)))
    colour = 1.0 + settings.colour * torch.from_numpy(rng.uniform(-1, 1, (n, 3, 1, 1)))
    contrast = 1.0 + settings.contrast * torch.from_numpy(rng.uniform(-1, 1, (n, 1, 1, 1)))
    mean = t.mean(dim=(1, 2, 3), keepdim=True)
    t = (t - mean) * contrast.float() + mean
    t = t * (gain * colour).float()
    sigma = torch.from_numpy(rng.uniform(0, settings.noise_grey / 255.0, (n, 1, 1, 1))).float()
    t = t + sigma * torch.randn(t.shape, generator=torch.Generator().manual_seed(
        int(rng.integers(2**31))))
    return t.clamp_(0.0, 1.0).contiguous(memory_format=torch.channels_last)


def blank_views(t: torch.Tensor, x: np.ndarray, lane: np.ndarray, obstacle: np.ndarray,
                probability: float, rng: np.random.Generator) -> tuple:
    """Replace each image with probability ``probability`` by a black, white, uniform-grey
    or uniform-noise one with no lane and no obstacle (module notes)."""
    lane, obstacle, x = lane.copy(), obstacle.copy(), x.copy()
    for i in np.flatnonzero(rng.random(len(t)) < probability):
        kind = int(rng.integers(4))
        if kind == 3:
            t[i] = torch.from_numpy(rng.random(t[i].shape, np.float32))
        else:
            t[i] = (0.0, 1.0, float(rng.uniform(0.1, 0.9)))[kind]
        lane[i] = obstacle[i] = False
        x[i] = np.nan
    return t, x, lane, obstacle


def perception_loss(raw: torch.Tensor, x: torch.Tensor, lane: torch.Tensor,
                    obstacle: torch.Tensor, views: torch.Tensor, arch: Architecture,
                    settings: PerceptionTrainSettings) -> torch.Tensor:
    """The training loss of a batch (module notes); labels in pixels."""
    target = encode_targets(torch.nan_to_num(x, nan=0.5 * arch.width), views, arch)
    w = float(arch.width)
    lane_f = lane.float()
    lane_err = (raw[:, :4] - target[:, :4]) * (w / settings.lane_scale_px)
    lane_loss = (F.huber_loss(lane_err, torch.zeros_like(lane_err), reduction="none").mean(1)
                 * lane_f).sum() / lane_f.sum().clamp(min=1.0)
    obs_f = (obstacle & lane).float()
    obs_err = (raw[:, 4] - target[:, 4]) / settings.obstacle_scale
    obs_loss = (F.huber_loss(obs_err, torch.zeros_like(obs_err), reduction="none")
                * obs_f).sum() / obs_f.sum().clamp(min=1.0)
    lane_bce = F.binary_cross_entropy_with_logits(raw[:, 5], lane_f)
    obs_bce = (F.binary_cross_entropy_with_logits(raw[:, 6], obstacle.float(), reduction="none")
               * lane_f).sum() / lane_f.sum().clamp(min=1.0)
    return lane_loss + obs_loss + PRESENCE_WEIGHT * (lane_bce + obs_bce)


def _split(recording, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame indices of training and validation, by whole drives (``sequence``)."""
    table = recording.table
    sequences = (np.asarray(table["sequence"]) if "sequence" in table
                 else np.arange(len(recording)))
    unique = np.unique(sequences)
    rng = np.random.default_rng(seed)
    n_val = int(round(fraction * len(unique)))
    if fraction > 0 and len(unique) >= 2:
        n_val = min(max(n_val, 1), len(unique) - 1)
    held = set(rng.choice(unique, size=n_val, replace=False).tolist()) if n_val else set()
    val = np.array([s in held for s in sequences])
    return np.flatnonzero(~val), np.flatnonzero(val)


def validation_summary(out: np.ndarray, data: ImageSet, arch: Architecture) -> dict:
    """Median lane-point error [px], median relative obstacle-distance error and presence
    accuracies of the network's outputs ``out`` (N, 7) [px, logits] for ``data``."""
    seen = data.lane & np.isfinite(data.x[:, :4]).all(axis=1)
    lane_err = np.abs(out[seen, :4] - data.x[seen, :4])
    both = data.obstacle & data.lane
    horizon = np.asarray(arch.horizon_rows)[data.views[both]]
    rel = np.abs((data.x[both, 4] - horizon) / np.maximum(out[both, 4] - horizon, 1e-3) - 1.0)
    return {"lane_point_error_px_median": float(np.median(lane_err)) if lane_err.size else 0.0,
            "obstacle_rel_error_median": float(np.median(rel)) if rel.size else 0.0,
            "lane_presence_accuracy": float(np.mean((out[:, 5] > 0) == data.lane)),
            "obstacle_presence_accuracy": float(np.mean((out[seen, 6] > 0)
                                                        == data.obstacle[seen]))
            if seen.any() else 1.0}


def train_perception(data, out: Path, settings: PerceptionTrainSettings,
                     resume: bool = False, progress: bool = True,
                     init: Path | None = None) -> dict:
    """Train on the data set(s) ``data`` and write ``out`` (weights), ``out.json``
    (architecture, settings, history) and, while running, the checkpoint ``out.ckpt``.

    Parameters
    ----------
    data : Path or sequence of Path
        One data set, or several of the same camera rig whose frames are pooled (a DAgger
        round's aggregate; each set's drives are split into training and validation).
    init : Path, optional
        Weights of the same architecture to start from (a later DAgger round) instead of a
        fresh initialisation; a row-anchor network's anchors may have been trained on the
        other targets (the layers are the same: tangent-line weights start a paint network).

    Raises
    ------
    hybrid_drive.dataset.DatasetError
        A data set is not valid, has no labels or too few frames, or the rigs differ.
    hybrid_drive.models.perception_cnn.PerceptionError
        ``init`` cannot be loaded or is of another architecture.
    """
    from hybrid_drive.dataset import DatasetError, open_dataset

    t_start = time.perf_counter()
    sources = [Path(data)] if isinstance(data, (str, Path)) else [Path(d) for d in data]
    recordings = [open_dataset(d) for d in sources]
    for d, recording in zip(sources, recordings):
        if len(recording) < 2:
            raise DatasetError(f"{d} has {len(recording)} frame(s); training needs at least 2")
        if not recording.labelled:
            raise DatasetError(f"{d} has no labels (p_lt ... p_o per view) to train on")
        if recording.rig.to_dict() != recordings[0].rig.to_dict():
            raise DatasetError(f"{d} was recorded with another camera rig than {sources[0]}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    checkpoint = out.with_suffix(out.suffix + ".ckpt")
    torch.manual_seed(settings.seed)
    rig = recordings[0].rig
    anchors = settings.anchors if settings.arch == "rows" else "tangent"
    if anchors == "paint":
        for d, recording in zip(sources, recordings):
            if "curvature" not in recording.table:
                raise DatasetError(f"{d} has no 'curvature' column, which anchors on the paint "
                                   f"are trained with (or train with anchors = 'tangent')")
    arch = Architecture.for_rig(rig, settings.shared, settings.bottleneck, kind=settings.arch,
                                anchors=anchors)
    stride = arch.input_stride
    start = None
    if init is not None:  # before the images load, so that a bad file fails at once
        start = load_perception(init, rig)
        if start.arch.kind != arch.kind or replace(
                start.arch, anchors=arch.anchors, ground_to_image=arch.ground_to_image) != arch:
            raise PerceptionError(f"--init {init} is a {start.arch.kind} network of another "
                                  f"architecture than the one trained here")
    parts_train, parts_val = [], []
    for recording in recordings:
        train_frames, val_frames = _split(recording, settings.validation_fraction,
                                          settings.seed)
        if not len(val_frames):
            val_frames = train_frames[-1:]
            train_frames = train_frames[:-1]
        parts_train.append((recording, train_frames))
        parts_val.append((recording, val_frames))
    train = load_images(parts_train, progress, stride)
    val = load_images(parts_val, progress, stride)
    if start is not None:
        net = build_network(arch)  # this architecture's buffers, the start's layers
        net.load_state_dict(start.trained_net.state_dict())
    else:
        net = build_network(arch)
        if arch.kind == "paper":
            net.set_anchor(torch.from_numpy(train.x).float(), torch.from_numpy(train.lane),
                           torch.from_numpy(train.obstacle), torch.from_numpy(train.views).long())
    net = net.to(memory_format=torch.channels_last)
    optimiser = torch.optim.Adam(net.parameters(), lr=settings.learning_rate)
    val_images = bgr_to_input(val.images)  # loaded at the network's input size
    val_views = torch.from_numpy(val.views).long()
    val_x = torch.from_numpy(val.x).float()
    val_lane, val_obs = torch.from_numpy(val.lane), torch.from_numpy(val.obstacle)
    val_kappa = torch.from_numpy(np.nan_to_num(val.curvature)).float()
    precision = resolve_precision(settings.precision)

    def loss_of(images, views, x, lane, obstacle, kappa):
        """The loss and the network's (N, 7) outputs (decoded on demand)."""
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
            raw = net.heads(images, views) if arch.kind == "rows" else \
                net.raw(images, views).float()
        if arch.kind == "rows":
            from .row_anchor_cnn import row_anchor_loss

            loss = row_anchor_loss(net, raw, x, lane, obstacle, views, kappa,
                                   obstacle_weight=settings.obstacle_weight)
            return loss, lambda: net.decode(raw, views, kappa)
        loss = perception_loss(raw, x, lane, obstacle, views, arch, settings)
        return loss, lambda: net.decode(raw, views)

    def train_step(indices: torch.Tensor, generator: torch.Generator) -> float:
        rng = np.random.default_rng(int(torch.randint(2**31, (1,), generator=generator)))
        batch = train.subset(indices.numpy())
        images, x = augment_batch(batch, rig, arch, settings, rng)
        lane, obstacle = batch.lane, batch.obstacle
        if arch.kind == "rows" and settings.blank_p > 0:
            images, x, lane, obstacle = blank_views(images, x, lane, obstacle,
                                                    settings.blank_p, rng)
        views = torch.from_numpy(batch.views).long()
        loss, _ = loss_of(images, views, torch.from_numpy(x).float(), torch.from_numpy(lane),
                          torch.from_numpy(obstacle),
                          torch.from_numpy(np.nan_to_num(batch.curvature)).float())
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        return float(loss.detach())

    def validate() -> dict:
        losses, outs = [], []
        with torch.no_grad():
            for i in range(0, len(val), 64):
                sl = slice(i, i + 64)
                loss, decoded = loss_of(val_images[sl], val_views[sl], val_x[sl], val_lane[sl],
                                        val_obs[sl], val_kappa[sl])
                losses.append(float(loss) * len(val_views[sl]))
                outs.append(decoded().float().numpy())
        return {"val_loss": sum(losses) / len(val),
                **validation_summary(np.concatenate(outs), val, arch)}

    result = fit(net, optimiser, train_step, len(train), validate, epochs=settings.epochs,
                 batch_size=settings.batch_size, patience=settings.patience, seed=settings.seed,
                 checkpoint=checkpoint, resume=resume, lr_schedule=cosine_factor,
                 max_seconds=60.0 * settings.max_minutes, progress=progress, unit="batch")
    net.load_state_dict(result.best_state)
    report = {"settings": asdict(settings), "data": [str(d.resolve()) for d in sources],
              "data_settings": [r.meta.get("settings") for r in recordings],
              "data_frames": sum(len(r) for r in recordings),
              "init": str(init) if init is not None else None,
              "train_images": len(train), "validation_images": len(val),
              "precision": precision, "best_validation_loss": result.best_loss,
              "stopped": result.stopped, "history": result.history,
              "wall_time_s": time.perf_counter() - t_start, "torch": torch.__version__,
              "calibration": rig.to_dict()}
    save_weights(net, out, report)
    checkpoint.unlink(missing_ok=True)
    return report
