"""The perception CNN (paper sec. III-A, Table "Parameters of the five convolutional layers").

Each camera image (320 x 240, RGB) goes through five convolutional layers with ReLU and no
pooling — 24, 36, 48 channels with 5 x 5 kernels and stride 2, then 64 and 128 channels with
3 x 3 kernels and stride 1 — and fully connected layers of 500, 100, 20 and 5 outputs, the
regressed X = [p_lt, p_lb, p_rt, p_rb, p_o] of eq. 1 in pixels.

Documented choices where the paper is silent or contradicts itself:

- **Kernels of layers 4-5: 3 x 3.** The text says 3 x 3 (as in Bojarski et al., whose
  configuration the paper says it follows), the table says 5 x 5. Only 3 x 3 without padding
  gives the paper's feature-map width of 33: 320 -> 158 -> 77 -> 37 -> 35 -> 33 and
  240 -> 118 -> 57 -> 27 -> 25 -> 23 (the paper writes 25 x 33 x 128; with 5 x 5 it would be
  19 x 29).
- **The first fully connected layer is factored.** Flattening 23 x 33 x 128 into 500 outputs
  takes 48.6 M weights (194 MB), not "a few MB". The layer is written as a learned 1 x 1
  projection of the 128 channels to ``bottleneck`` (8) channels at every position followed by
  the dense 500-output layer over 23 x 33 x 8: a rank-structured version of the same affine map
  from the whole feature map (W = W_2 (I (x) W_1)), 3.0 M weights. It keeps every position (no
  pooling), which a point regressor needs.
- **Batch normalisation while training** (not in the paper): after each convolution, so that
  the network learns faster within its 30-minute budget on two CPU cores; for inference
  it is folded into the convolutions (:func:`fold_batch_norm`), leaving exactly the five
  convolutions with ReLU of the table.
- **Activation of the fully connected layers: ELU.** The paper names ReLU for the
  convolutions only; with ReLU the narrow 100- and 20-unit layers lost units while training
  and the regression stalled.
- **Anchors.** The network regresses each view's outputs about that view's mean over the
  training set (a buffer set once before training, ``anchor``), so that training starts from
  the mean lane of each camera rather than from the image centre.
- **Presence.** X alone cannot say "this camera sees no lane" (the left camera in the leftmost
  lane) or "no obstacle"; a second head of the 20-unit layer gives two logits, lane present and
  obstacle present. With the obstacle absent p_o is set to the horizon row (eq. 6 -> infinity).
- **Output scaling.** The network regresses the lane points as (p - W/2) / W and the obstacle
  row as log(p_o - horizon) (so the squared error of that output is the squared relative error
  of the eq. 6 distance); ``forward`` turns both back into pixels.
- **One network per view or one shared network.** ``shared=True`` gives one network whose
  first fully connected layer also takes the one-hot view; ``shared=False`` the paper's
  "multiple CNNs", one per camera. docs/decisions.md quotes the comparison.

Weights are a ``torch.save`` of the state dict (loaded with ``weights_only=True``: loading runs
no code from the file) with a JSON file beside them holding the architecture and the camera rig
they were trained for.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from hybrid_drive.camera import VIEWS, CameraRig
from hybrid_drive.geometry import Percept

from .allocator import keep_freed_memory
from .settings import ANCHOR_KINDS, ARCHITECTURES

#: The committed weights of each network (``hybrid-drive train perception-loop`` made the
#: row-anchor ones, ``hybrid-drive train perception --arch paper`` the paper's).
COMMITTED_WEIGHTS = {"rows": Path(__file__).parent / "weights" / "perception_rows.pt",
                     "paper": Path(__file__).parent / "weights" / "perception_cnn.pt"}
#: The weights every ``--perception cnn`` run loads unless told otherwise.
DEFAULT_WEIGHTS = COMMITTED_WEIGHTS["rows"]
#: Conv layers (channels, kernel, stride): Table "Parameters of the five convolutional layers".
CONV_LAYERS = ((24, 5, 2), (36, 5, 2), (48, 5, 2), (64, 3, 1), (128, 3, 1))
#: Fully connected layers after the convolutions (sec. V-A-2: "500, 100, 20, 5").
DENSE_LAYERS = (500, 100, 20)
N_OUTPUTS = 5
#: Arithmetic of :class:`PerceptionModel`'s forward pass.
INFERENCE_PRECISIONS = ("fp32", "bf16")
#: Smallest height of an obstacle's contact row above the horizon the output can express [px].
MIN_OBSTACLE_ROWS = 0.25


def bf16_kernels() -> bool:
    """Whether oneDNN has bfloat16 kernels on this CPU (AMX or AVX512-BF16), where the
    ``"bf16"`` precision of training and inference pays."""
    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


class PerceptionError(ValueError):
    """Missing, unreadable or mismatched perception weights, or images of the wrong kind."""


@dataclass(frozen=True)
class Architecture:
    """What a weights file holds (saved in its JSON).

    Attributes
    ----------
    shared : bool
        One network for the three views with a one-hot view input (True) or one per view.
    bottleneck : int
        Channels of the 1 x 1 projection before the first fully connected layer.
    width, height : int
        Image size [px].
    horizon_rows : tuple of float
        Each view's horizon row [px] (from the rig; the origin of the p_o output).
    batch_norm : bool
        Batch normalisation after each convolution while training (folded into the
        convolution's weights for inference, so the deployed network is the paper's).
    kind : {"paper", "rows"}
        The paper's regression network (this module) or the row-anchor network
        (:mod:`.row_anchor_cnn`; ``shared`` and ``bottleneck`` do not apply to it). Weights
        files written before the row-anchor network existed have no ``kind``: ``"paper"``.
    anchors : {"tangent", "paint"}
        What a row-anchor network's anchors are trained on (:mod:`.row_anchor_cnn`): the
        labels' tangent lines (weights files without the key) or the painted boundaries.
    ground_to_image : tuple
        Each view's 3 x 3 homography from the ground plane (vehicle frame, z = 0) [m] to
        pixels, (3, 3, 3) nested tuples; the ``"paint"`` read-out needs it (the rig's
        calibration, as ``horizon_rows`` is), the others leave it empty.
    """

    shared: bool = True
    bottleneck: int = 8
    width: int = 320
    height: int = 240
    horizon_rows: tuple = (119.5, 119.5, 119.5)
    batch_norm: bool = True
    kind: str = "paper"
    anchors: str = "tangent"
    ground_to_image: tuple = ()

    def __post_init__(self) -> None:
        if self.kind not in ARCHITECTURES:
            raise ValueError(f"architecture kind must be one of {ARCHITECTURES}, got "
                             f"{self.kind!r}")
        if self.anchors not in ANCHOR_KINDS:
            raise ValueError(f"architecture anchors must be one of {ANCHOR_KINDS}, got "
                             f"{self.anchors!r}")
        if self.anchors == "paint" and self.kind != "rows":
            raise ValueError("only the row-anchor network has anchors on the paint")
        # JSON gives lists: nested tuples keep the architecture hashable and comparable
        object.__setattr__(self, "horizon_rows", tuple(float(v) for v in self.horizon_rows))
        object.__setattr__(self, "ground_to_image", tuple(
            tuple(tuple(float(v) for v in row) for row in h) for h in self.ground_to_image))

    @classmethod
    def for_rig(cls, rig: CameraRig, shared: bool = True, bottleneck: int = 8,
                batch_norm: bool = True, kind: str = "paper",
                anchors: str = "tangent") -> "Architecture":
        """The architecture for a camera rig's image size, horizons and (anchors on the paint)
        ground homographies."""
        width, height = rig.image_size
        ground = [c.projection[:, [0, 1, 3]] for c in rig.cameras]  # (x, y, 1) -> (u, v, w)
        homographies = tuple(h / np.linalg.norm(h) for h in ground) if anchors == "paint" \
            else ()
        return cls(shared, bottleneck, width, height,
                   tuple(float(c.horizon_row) for c in rig.cameras), batch_norm, kind,
                   anchors, homographies)

    @property
    def input_stride(self) -> int:
        """Downsampling of the camera image before the network (1: full size)."""
        from .row_anchor_cnn import INPUT_STRIDE

        return INPUT_STRIDE if self.kind == "rows" else 1

    @property
    def input_size(self) -> tuple[int, int]:
        """(height, width) of the network's input images [px]."""
        return self.height // self.input_stride, self.width // self.input_stride


def feature_map_size(width: int, height: int) -> tuple[int, int]:
    """(height, width) of the last convolution's output for an image [px]."""
    for _, k, s in CONV_LAYERS:
        width, height = (width - k) // s + 1, (height - k) // s + 1
    return height, width


def build_network(arch: Architecture) -> nn.Module:
    """The untrained network of ``arch``: :class:`PerceptionNet` (``"paper"``) or
    :class:`~.row_anchor_cnn.RowAnchorNet` (``"rows"``). Both map (images, views) to (N, 7)."""
    if arch.kind == "rows":
        from .row_anchor_cnn import RowAnchorNet

        return RowAnchorNet(arch)
    return PerceptionNet(arch)


def network_flops(arch: Architecture) -> float:
    """Floating-point operations of one image through the inference network (2 per
    multiply-add of the convolutions and fully connected layers; biases and ReLU left out)."""
    if arch.kind == "rows":
        from .row_anchor_cnn import row_anchor_flops

        return row_anchor_flops(arch.width, arch.height)
    flops, channels, width, height = 0.0, 3, arch.width, arch.height
    for out, k, s in CONV_LAYERS:
        width, height = (width - k) // s + 1, (height - k) // s + 1
        flops += 2.0 * width * height * out * channels * k * k
        channels = out
    flops += 2.0 * width * height * arch.bottleneck * channels
    size = arch.bottleneck * width * height + (len(VIEWS) if arch.shared else 0)
    for out in DENSE_LAYERS + (N_OUTPUTS + 2,):
        flops += 2.0 * size * out
        size = out
    return flops


class PerceptionCNN(nn.Module):
    """One regressor: image -> 5 normalised outputs and 2 presence logits.

    Parameters
    ----------
    arch : Architecture
    view_inputs : int
        Extra inputs of the first fully connected layer (3 for the shared network's one-hot
        view, 0 for a per-view network).
    """

    def __init__(self, arch: Architecture, view_inputs: int = 0) -> None:
        super().__init__()
        layers, channels = [], 3
        for out, k, s in CONV_LAYERS:
            layers.append(nn.Conv2d(channels, out, k, s, bias=not arch.batch_norm))
            if arch.batch_norm:
                layers.append(nn.BatchNorm2d(out))
            layers.append(nn.ReLU(inplace=True))
            channels = out
        # linear (no ReLU): with the dense layer after it, one factored affine map
        layers += [nn.Conv2d(channels, arch.bottleneck, 1), nn.Flatten()]
        self.features = nn.Sequential(*layers)
        fh, fw = feature_map_size(arch.width, arch.height)
        if fh < 1 or fw < 1:
            raise PerceptionError(f"images of {arch.width} x {arch.height} px are too small "
                                  f"for five convolutions")
        self.view_inputs = view_inputs
        dense, size = [], arch.bottleneck * fh * fw + view_inputs
        for out in DENSE_LAYERS:
            dense += [nn.Linear(size, out), nn.ELU(inplace=True)]
            size = out
        self.dense = nn.Sequential(*dense)
        self.points = nn.Linear(size, N_OUTPUTS)
        self.presence = nn.Linear(size, 2)

    def forward(self, images: torch.Tensor, onehot: torch.Tensor | None = None) -> torch.Tensor:
        z = self.features(images)
        if self.view_inputs:
            z = torch.cat([z, onehot], dim=1)
        h = self.dense(z)
        return torch.cat([self.points(h), self.presence(h)], dim=1)


class PerceptionNet(nn.Module):
    """The perception of the three cameras: images -> X in pixels and presence logits.

    Parameters
    ----------
    arch : Architecture

    Notes
    -----
    ``forward(images, views)`` takes float32 images (N, 3, H, W), RGB in [0, 1], and the view
    index (0 left, 1 middle, 2 right) of each; it returns (N, 7): X [px] and the logits of
    lane present and obstacle present. ``raw`` gives the normalised outputs training uses.
    """

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        self.arch = arch
        if arch.shared:
            self.nets = nn.ModuleList([PerceptionCNN(arch, view_inputs=len(VIEWS))])
        else:
            self.nets = nn.ModuleList([PerceptionCNN(arch) for _ in VIEWS])
        self.register_buffer("horizon", torch.tensor(arch.horizon_rows, dtype=torch.float32))
        self.register_buffer("anchor", torch.zeros(len(VIEWS), N_OUTPUTS + 2))

    def raw(self, images: torch.Tensor, views: torch.Tensor) -> torch.Tensor:
        """Normalised outputs (N, 7) (see the module notes)."""
        x = (images - 0.5) * 4.0
        if self.arch.shared:
            onehot = nn.functional.one_hot(views, len(VIEWS)).to(x.dtype)
            return self.nets[0](x, onehot) + self.anchor[views]
        out = x.new_empty((x.shape[0], N_OUTPUTS + 2))
        for v, net in enumerate(self.nets):
            sel = views == v
            if bool(sel.any()):
                out[sel] = net(x[sel])
        return out + self.anchor[views]

    def set_anchor(self, x: torch.Tensor, lane: torch.Tensor, obstacle: torch.Tensor,
                   views: torch.Tensor) -> None:
        """Set each view's anchor to the mean normalised target of training labels X [px]
        (where seen) and to the log-odds of its lane and obstacle presence."""
        target = encode_targets(torch.nan_to_num(x, nan=0.0), views, self.arch)
        anchor = torch.zeros_like(self.anchor)
        for v in range(len(VIEWS)):
            sel = views == v
            seen, obs = sel & lane, sel & lane & obstacle
            if bool(seen.any()):
                anchor[v, :4] = target[seen, :4].mean(0)
            if bool(obs.any()):
                anchor[v, 4] = target[obs, 4].mean()
            p_lane = (seen.sum() + 1.0) / (sel.sum() + 2.0)
            p_obs = (obs.sum() + 1.0) / (seen.sum() + 2.0)
            anchor[v, 5] = torch.log(p_lane / (1 - p_lane))
            anchor[v, 6] = torch.log(p_obs / (1 - p_obs))
        self.anchor.copy_(anchor)

    def decode(self, raw: torch.Tensor, views: torch.Tensor) -> torch.Tensor:
        """Normalised outputs -> X [px] and the two logits."""
        w = float(self.arch.width)
        lanes = raw[:, :4] * w + 0.5 * w
        p_o = self.horizon[views] + torch.exp(raw[:, 4:5].clamp(max=8.0)).squeeze(1)
        return torch.cat([lanes, p_o[:, None], raw[:, 5:]], dim=1)

    def forward(self, images: torch.Tensor, views: torch.Tensor) -> torch.Tensor:
        return self.decode(self.raw(images, views), views)


def encode_targets(x: torch.Tensor, views: torch.Tensor, arch: Architecture) -> torch.Tensor:
    """X [px] (N, 5) -> the normalised regression targets of :meth:`PerceptionNet.raw`."""
    w = float(arch.width)
    horizon = torch.tensor(arch.horizon_rows, dtype=x.dtype)[views]
    lanes = (x[:, :4] - 0.5 * w) / w
    rows = torch.clamp(x[:, 4] - horizon, min=MIN_OBSTACLE_ROWS)
    return torch.cat([lanes, torch.log(rows)[:, None]], dim=1)


def images_to_tensor(images: np.ndarray, arch: Architecture) -> torch.Tensor:
    """BGR uint8 images (N, H, W, 3) as the network's input (N, 3, H, W), channels-last.

    Raises
    ------
    PerceptionError
        Not uint8, or not (N, height, width, 3) of the network's image size.
    """
    images = np.asarray(images)
    if images.dtype != np.uint8:
        raise PerceptionError(f"images must be uint8 (8-bit BGR), got {images.dtype}")
    want = (arch.height, arch.width, 3)
    if images.ndim != 4 or images.shape[1:] != want:
        raise PerceptionError(f"images must be (N, {want[0]}, {want[1]}, 3) BGR, got "
                              f"{images.shape}")
    if arch.input_stride != 1:
        images = downsample(images, arch.input_stride)
    return bgr_to_input(images)


def bgr_to_input(images: np.ndarray) -> torch.Tensor:
    """BGR uint8 images (N, h, w, 3), already at the network's input size, as its input
    (N, 3, h, w): RGB in [0, 1], channels-last. No checks (:func:`images_to_tensor` has them).
    The channels are swapped by ``cv2.cvtColor``, a fifth of the time of numpy's strided copy
    of ``images[..., ::-1]`` (the same bytes)."""
    import cv2

    images = np.ascontiguousarray(images)
    rgb = np.empty_like(images)
    for bgr, out in zip(images, rgb):
        cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB, dst=out)
    t = torch.from_numpy(rgb).permute(0, 3, 1, 2)
    return t.float().div_(255.0).contiguous(memory_format=torch.channels_last)


def downsample(images: np.ndarray, stride: int) -> np.ndarray:
    """Images (N, H, W, 3) averaged over ``stride`` x ``stride`` blocks (``cv2.INTER_AREA``)."""
    import cv2

    n, h, w, _ = images.shape
    out = np.empty((n, h // stride, w // stride, 3), np.uint8)
    for image, small in zip(images, out):
        cv2.resize(image, (w // stride, h // stride), dst=small, interpolation=cv2.INTER_AREA)
    return out


def outputs_to_percepts(out: np.ndarray, arch: Architecture) -> list[Percept]:
    """Network outputs (3 k, 7), three views per frame -> k percepts.

    A view whose lane logit is negative reports no lane (NaN labels); one whose obstacle logit
    is negative reports p_o at the horizon (no obstacle).
    """
    out = np.asarray(out, dtype=float).reshape(-1, len(VIEWS), N_OUTPUTS + 2)
    percepts = []
    for frame in out:
        lane = frame[:, 5] > 0.0
        obstacle = (frame[:, 6] > 0.0) & lane
        x = frame[:, :N_OUTPUTS].copy()
        x[:, 4] = np.where(obstacle, x[:, 4], np.asarray(arch.horizon_rows))
        x[~lane] = math.nan
        percepts.append(Percept(x, lane, obstacle))
    return percepts


def fold_batch_norm(net: nn.Module) -> nn.Module:
    """A copy of ``net`` (eval mode) with every batch norm that follows a convolution in a
    ``Sequential`` folded into that convolution."""
    import copy

    from torch.nn.utils.fusion import fuse_conv_bn_eval

    net = copy.deepcopy(net).eval()
    for module in list(net.modules()):
        if not isinstance(module, nn.Sequential):
            continue
        fused = []
        for layer in module:
            if isinstance(layer, nn.BatchNorm2d) and fused and isinstance(fused[-1], nn.Conv2d):
                fused[-1] = fuse_conv_bn_eval(fused[-1], layer)
            else:
                fused.append(layer)
        if len(fused) != len(module):
            module._modules.clear()
            for i, layer in enumerate(fused):
                module.add_module(str(i), layer)
    return net


class PerceptionModel:
    """A loaded network, ready to turn the three camera images of a tick into a percept.

    Parameters
    ----------
    net : PerceptionNet or RowAnchorNet
    meta : dict, optional
        The JSON beside the weights (training settings and validation figures).
    precision : {"fp32", "bf16", "auto"}
        Arithmetic of the forward pass: float32, or the convolutions and dense layers in
        bfloat16 under ``torch.autocast`` (weights stay float32; outputs are float32);
        ``"auto"`` is bf16 where oneDNN has bfloat16 kernels (:func:`bf16_kernels`). bf16
        pays where oneDNN has bfloat16 kernels (AMX, AVX512-BF16); docs/perception.md
        quotes its speed and accuracy against float32.

    Notes
    -----
    Creating one raises the C allocator's thresholds for the process
    (:func:`~.allocator.keep_freed_memory`): a tick's tensors then reuse freed memory
    instead of faulting in fresh pages.
    """

    def __init__(self, net: nn.Module, meta: dict | None = None,
                 precision: str = "fp32") -> None:
        keep_freed_memory()
        self.precision = precision
        #: The network as trained (batch norms unfolded): where a later training starts.
        self.trained_net = net
        self.net = fold_batch_norm(net).to(memory_format=torch.channels_last)
        self.meta = meta or {}
        self.arch = net.arch
        self._views = torch.arange(len(VIEWS))
        #: An ONNX Runtime session that runs the network instead of PyTorch
        #: (:func:`hybrid_drive.models.export.use_onnx_runtime`); None: PyTorch.
        self.session = None

    @property
    def precision(self) -> str:
        """``"fp32"`` or ``"bf16"``: arithmetic of the forward pass (settable)."""
        return self._precision

    @precision.setter
    def precision(self, value: str) -> None:
        if value == "auto":
            value = "bf16" if bf16_kernels() else "fp32"
        if value not in INFERENCE_PRECISIONS:
            raise PerceptionError(f"perception precision must be one of "
                                  f"{INFERENCE_PRECISIONS}, got {value!r}")
        self._precision = value

    @property
    def uses_curvature(self) -> bool:
        """Whether the reading takes the map's curvature (anchors on the paint)."""
        return self.arch.anchors == "paint"

    def inputs(self, x: torch.Tensor, views: torch.Tensor, curvature=0.0) -> dict:
        """The network's named inputs (the ONNX graph's names, in the forward's order):
        ``images`` and ``views``, and for anchors on the paint ``curvature`` (N,) [1/m] from a
        number or one per image (a non-finite one counts as 0)."""
        named = {"images": x, "views": views}
        if self.uses_curvature:
            kappa = np.nan_to_num(np.broadcast_to(np.asarray(curvature, np.float32), len(x)),
                                  nan=0.0, posinf=0.0, neginf=0.0)
            named["curvature"] = torch.from_numpy(np.ascontiguousarray(kappa))
        return named

    def outputs(self, images: np.ndarray, views: np.ndarray | None = None,
                curvature=0.0) -> np.ndarray:
        """Raw outputs (N, 7) for BGR uint8 images (N, H, W, 3); views default to
        left, middle, right repeated; ``curvature``: the navigation map's at the car [1/m,
        positive left], a number or one per image (read by networks whose anchors are on
        the paint, :mod:`.row_anchor_cnn`; a non-finite one counts as 0)."""
        x = images_to_tensor(images, self.arch)
        v = (torch.as_tensor(np.asarray(views), dtype=torch.long) if views is not None
             else self._views.repeat(math.ceil(len(x) / len(VIEWS)))[:len(x)])
        named = self.inputs(x, v, curvature)
        if self.session is not None:
            return self.session.run(None, {k: a.contiguous().numpy()
                                           for k, a in named.items()})[0]
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16,
                                                    enabled=self.precision == "bf16"):
            return self.net(*named.values()).float().numpy()

    def perceive_images(self, images: np.ndarray, curvature: float = 0.0) -> Percept:
        """The percept of one tick's three images (3, H, W, 3), left, middle, right;
        ``curvature``: the navigation map's at the car [1/m] (:meth:`outputs`)."""
        if np.asarray(images).shape[:1] != (len(VIEWS),):
            raise PerceptionError(f"a tick has {len(VIEWS)} images (left, middle, right), got "
                                  f"{np.asarray(images).shape}")
        return outputs_to_percepts(self.outputs(images, curvature=curvature), self.arch)[0]


def _half_precision_keys(net: nn.Module) -> set:
    """State-dict keys stored as float16: the parameters and batch-norm statistics (the
    fixed buffers, such as pixel positions and horizons, stay float32)."""
    keys = {k for k, _ in net.named_parameters()}
    keys.update(k for k, _ in net.named_buffers() if "running_" in k)
    return keys


def weights_meta_path(path: Path) -> Path:
    """The JSON file beside a weights file."""
    return Path(path).with_suffix(".json")


def save_weights(net: nn.Module, path: Path, extra: dict | None = None) -> None:
    """Write the state dict (float16, halving the file) and its JSON, each through a
    temporary name."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    half = _half_precision_keys(net)
    state = {k: (v.half() if v.is_floating_point() and k in half else v)
             for k, v in net.state_dict().items()}
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    meta = {"architecture": asdict(net.arch), **(extra or {})}
    mtmp = path.with_name(f".{path.stem}.json.tmp")
    mtmp.write_text(json.dumps(meta, indent=2) + "\n")
    os.replace(mtmp, weights_meta_path(path))


def load_perception(path: Path | None = None, rig: CameraRig | None = None,
                    precision: str = "fp32", arch: str = "rows") -> PerceptionModel:
    """Load perception weights (``weights_only=True``: no code from the file runs).

    Parameters
    ----------
    path : Path, optional
        Weights file; its JSON (architecture) must lie beside it. Default: the committed
        ones of ``arch``.
    rig : CameraRig, optional
        When given, the weights must have been trained for its image size and horizons.
    precision : {"fp32", "bf16", "auto"}
        Of the forward pass (:class:`PerceptionModel`).
    arch : {"rows", "paper"}
        Whose committed weights load when ``path`` is None.

    Raises
    ------
    PerceptionError
        Missing, truncated or unreadable files, weights of another network, another rig, or
        an unknown precision.
    """
    if arch not in COMMITTED_WEIGHTS:
        raise PerceptionError(f"perception architecture must be one of "
                              f"{tuple(COMMITTED_WEIGHTS)}, got {arch!r}")
    path = Path(path or COMMITTED_WEIGHTS[arch])
    hint = (f"(train them with 'hybrid-drive train perception-loop --work DIR --out {path}')"
            if arch == "rows" else
            f"(train them with 'hybrid-drive train perception --data DIR --out {path}')")
    meta_path = weights_meta_path(path)
    if not path.is_file():
        raise PerceptionError(f"perception weights {path} not found {hint}")
    if not meta_path.is_file():
        raise PerceptionError(f"perception weights {path} lack their {meta_path.name} "
                              f"(architecture) {hint}")
    try:
        meta = json.loads(meta_path.read_text())
        arch = Architecture(**meta["architecture"])
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise PerceptionError(f"{meta_path} is not a perception-weights description: "
                              f"{exc}") from None
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a truncated or corrupt file
        raise PerceptionError(f"perception weights {path} cannot be read: "
                              f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                              ) from None
    try:
        net = build_network(arch)
        if not isinstance(state, dict):
            raise RuntimeError("not a state dict")
        net.load_state_dict({k: v.float() for k, v in state.items()})
    except (RuntimeError, AttributeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "mismatch"
        raise PerceptionError(f"perception weights {path} do not fit their architecture: "
                              f"{first}") from None
    if rig is not None:
        want = Architecture.for_rig(rig, arch.shared, arch.bottleneck, kind=arch.kind,
                                    anchors=arch.anchors)
        if (want.width, want.height) != (arch.width, arch.height) or not np.allclose(
                want.horizon_rows, arch.horizon_rows, atol=0.5) or not np.allclose(
                want.ground_to_image, arch.ground_to_image, rtol=1e-3, atol=1e-6):
            raise PerceptionError(f"perception weights {path} were trained for "
                                  f"{arch.width} x {arch.height} px images with horizons "
                                  f"{arch.horizon_rows}, not this camera rig")
    return PerceptionModel(net, meta, precision)


def validation_pixel_sigma(model: PerceptionModel, default: float = 3.0) -> float:
    """Robust standard deviation of the lane points' error on the training run's validation
    set [px] (1.4826 x the median absolute error of the best epoch), for the lane filter's
    measurement noise; ``default`` when the weights do not record it."""
    history = model.meta.get("history") or []
    best = min(history, key=lambda h: h.get("val_loss", math.inf), default=None)
    value = (best or {}).get("lane_point_error_px_median")
    return 1.4826 * float(value) if value and math.isfinite(value) else default
