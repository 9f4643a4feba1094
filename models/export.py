"""``hybrid-drive export``: the perception network as ONNX, checked with ONNX Runtime.

The exported graph is the inference network (batch norms folded into the convolutions): inputs
``images`` float32 (N, 3, H, W) RGB in [0, 1] at the network's input size
(:attr:`~.perception_cnn.Architecture.input_size`: the camera image, or for the row-anchor
network its 2 x 2 average), ``views`` int64 (N,) (0 left, 1 middle, 2 right) and, for a
network whose anchors are on the paint, ``curvature`` float32 (N,) (the map's at the car
[1/m]); output ``outputs`` float32 (N, 7) = X [px] and the lane / obstacle logits, with a
dynamic batch size. After writing, the file is run by ONNX Runtime on camera images of every
view and its outputs must match PyTorch's within ``tolerance`` (relative to the output's
magnitude, and to at least half the image width for the lane points and 1 for the rest:
:func:`output_difference`).
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

from hybrid_drive.camera import VIEWS

from .perception_cnn import PerceptionModel

OPSET = 17


class ExportError(ValueError):
    """The export failed or ONNX Runtime disagrees with PyTorch."""


def onnx_session(path: Path, threads: int | None = None):
    """An ONNX Runtime CPU session of an exported file."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    if threads is not None:
        options.intra_op_num_threads = threads
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def output_difference(got: np.ndarray, want: np.ndarray, width: float | None = None) -> float:
    """Largest difference of two (N, 7) output arrays, relative to each output's magnitude and
    at least to a floor: 1 for the obstacle row and the logits, and for the four lane points
    half the image ``width`` when given [px]. A lane point is decoded as raw x W + W / 2, a sum
    of terms of about W / 2 whose float32 rounding does not shrink when the sum is near 0 (an
    output of 0.007 px from random images differed by 1.2e-4 px, 8e-7 of W / 2)."""
    floor = np.ones(np.shape(want)[-1])
    if width is not None:
        floor[:4] = 0.5 * width
    return float(np.max(np.abs(got - want) / np.maximum(floor, np.abs(want))))


def export_onnx(model: PerceptionModel, out: Path, tolerance: float = 1e-4,
                batch: int = 6, seed: int = 0) -> float:
    """Write ``out`` and check it; returns the largest output difference
    (:func:`output_difference`).

    Raises
    ------
    ExportError
        The difference exceeds ``tolerance`` (nothing is left at ``out`` then).
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    arch = model.arch
    net = model.net.eval()
    images = check_images(model, batch, seed)
    views = torch.arange(batch, dtype=torch.long) % len(VIEWS)
    # one straight and one curved frame in turn, so that a paint network's bend is exercised
    named = model.inputs(images, views, [0.004 if (k // len(VIEWS)) % 2 else 0.0
                                         for k in range(batch)])
    args, names = tuple(named.values()), list(named)
    tmp = out.with_name(f".{out.stem}.tmp.onnx")
    try:
        # The TorchScript exporter (dynamo=False) needs no onnxscript and handles this plain
        # feed-forward graph exactly; torch 2.13 marks it deprecated.
        with torch.inference_mode(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(net, args, str(tmp), input_names=names,
                              output_names=["outputs"], opset_version=OPSET, dynamo=False,
                              dynamic_axes={**{n: {0: "batch"} for n in names},
                                            "outputs": {0: "batch"}})
            want = net(*args).numpy()
        got = onnx_session(tmp).run(None, {n: a.numpy() for n, a in zip(names, args)})[0]
        diff = output_difference(got, want, arch.width)
        if not diff <= tolerance:
            raise ExportError(f"ONNX Runtime's outputs differ from PyTorch's by {diff:.3g} "
                              f"(more than {tolerance:g}); {out} not written")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return diff


def check_images(model: PerceptionModel, batch: int, seed: int = 0) -> torch.Tensor:
    """``batch`` network inputs to check an export on: rendered camera views (left, middle,
    right in turn) of a straight and a curved road at seeded poses, as the network meets
    them. Uniform noise would not do for the row-anchor network: on it every distribution is
    flat, and its argmax and inlier tests sit on a knife's edge that float rounding tips."""
    from hybrid_drive.camera import CameraRig
    from hybrid_drive.sim import BUILTIN_SCENARIOS
    from hybrid_drive.sim.render import Renderer
    from hybrid_drive.sim.road import Road
    from hybrid_drive.sim.scene import Scene
    from hybrid_drive.sim.scenery import make_scenery

    from .perception_cnn import images_to_tensor

    rng = np.random.default_rng(seed)
    rig = CameraRig()
    frames = []
    for k in range(-(-batch // len(VIEWS))):
        road = Road(BUILTIN_SCENARIOS["curved-highway" if k % 2 else "lane-keep-straight"].road)
        scenery = make_scenery(road, "highway", "clear", rng, traffic=False)
        scene = Scene.at(road, float(rng.uniform(60.0, 400.0)),
                         (0.5 + float(rng.uniform(-0.3, 0.3))) * road.lane_width,
                         float(rng.uniform(-0.05, 0.05)))
        frames.append(Renderer(rig, scenery).render(scene, rng))
    return images_to_tensor(np.concatenate(frames)[:batch], model.arch)


def use_onnx_runtime(model: PerceptionModel, threads: int | None = None) -> PerceptionModel:
    """Run ``model`` with ONNX Runtime from now on: its graph exported and checked against
    PyTorch as :func:`export_onnx` does (within 1e-4), then held as ``model.session``.

    Parameters
    ----------
    model : PerceptionModel
    threads : int, optional
        ONNX Runtime's intra-op threads (default: its own choice, the physical cores).

    Returns
    -------
    PerceptionModel
        ``model`` itself.
    """
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "perception.onnx"
        export_onnx(model, path)
        model.session = onnx_session(path, threads)
    return model
