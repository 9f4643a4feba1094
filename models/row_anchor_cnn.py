"""The row-anchor perception network (``--arch rows``, the default): X of eq. 1 from dense heads.

The paper's network (:class:`~.perception_cnn.PerceptionNet`, ``--arch paper``) regresses the
five numbers of X with fully connected layers. This one keeps the image's spatial layout and
reads X off structured outputs, the design of Ultra Fast Lane Detection (Qin, Wang, Li,
ECCV 2020; UFLDv2, TPAMI 2022) with the expectation read-out of integral regression (Sun et
al., ECCV 2018):

- **Input**: the 320 x 240 camera image averaged down to 160 x 120
  (:func:`~.perception_cnn.images_to_tensor` does it with ``cv2.INTER_AREA``).
- **Backbone**: a fully convolutional network with batch normalisation (folded into the
  convolutions for inference): three 3 x 3 convolutions to 1/4 of the input (stride 8 of the
  camera image, 30 x 40 cells), three more to 1/8 with dilations 1, 2, 4 (a receptive field of
  most of the image, so a cell can tell the ego lane's boundary from its neighbours'), then up
  again to 1/4 and fused with the 1/4 features, the view's one-hot and the cell's column.
- **Boundary heads (row anchors)**: for each of the two boundary lines of the view's lane and
  each anchor row (:data:`ANCHOR_ROWS`: the centres of the cell rows below the horizon band,
  131.5 ... 235.5 px), a softmax over :data:`COLUMN_BINS` column bins of 2 px plus "absent".
  The 4 bins of a cell come from 4 output channels of the cell (a column pixel shuffle).
- **Read-out**: the column is the expectation over the bins within :data:`WINDOW_BINS` of
  the most likely one (a local soft-argmax: sub-pixel, and a two-peaked distribution near a
  lane line gives one of its peaks, not the empty middle); its weight is the probability
  mass in that window (low where the network is unsure or sees nothing).
- **Anchors on the paint, or on the tangent lines** (``Architecture.anchors``): eq. 2-6 want
  the boundary lines at the car, and the labels are those tangent lines; in a curve the paint
  bends away from them (8.5 px at the farthest anchor in a 250 m curve). ``"paint"`` (the
  default of new weights) trains the anchors on the painted boundaries
  (:meth:`RowAnchorNet.paint_targets`: the tangent labels bent by the road's curvature at the
  car) and straightens them again before the fit with the navigation map's curvature, the same
  curvature the controllers get (:meth:`RowAnchorNet.unbend`: each anchor to the ground
  through the view's ground homography, y -> y - kappa x^2 / 2 in the vehicle frame, back to
  the image). ``"tangent"`` (weights trained before) trains them on the tangent lines: the
  network then reads a compromise turned into the curve, a heading bias of about
  0.01-0.02 rad.
- **Line fit** (eq. 2-6 need lines): both lines of a view pass through one vanishing point on
  the view's horizon row (parallel ground lines). A weighted least-squares fit of that point's
  column u and the two slopes a_k, c_k(r) = u + a_k (r - horizon), in closed form
  (:func:`_fit_lines`), then once more on the anchors within :data:`INLIER_PX` of the first
  fit, gives p_lt, p_lb, p_rt, p_rb at rows 0 and H - 1 exactly as the paper's X.
- **Obstacle head**: the contact row as a softmax over the image rows below the horizon at
  1 px (8 sub-rows per cell row, pooled over the columns with a learnt attention), read out
  by a local soft-argmax; its presence logit is the log-sum-exp of a score per cell below
  the horizon (a soft maximum: a car covers few cells). The lane's presence logit comes from
  the features averaged over the image.
- **Confidence**: the lane logit is the smallest of the learnt presence logit, the weaker
  line's inlier anchor mass less :data:`MIN_ANCHORS` and :data:`MAX_FIT_RMS_PX` less the
  inliers' weighted RMS residual [px], so a view with too few confident anchors, or anchors that do
  not lie on two lines through a vanishing point, reports no lane (and the lane filter treats
  it as a dropout). Black, white and noise images are trained as views without a lane.

The forward pass returns the same (N, 7) as the paper's network (X [px], lane and obstacle
logits), so the geometry, the filter, the evaluation and the ONNX export take either; a
``"paint"`` network also takes the map's curvature at the car, (N,) [1/m, positive left].
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

#: Downsampling of the camera image before the network.
INPUT_STRIDE = 2
#: Stride of the 1/4-scale cells in camera pixels.
CELL_PX = 8
#: Column bins of a boundary head: 2 px wide over the 320-pixel image.
COLUMN_BINS = 160
#: First cell row of the anchors (cell rows 16-29 of the 30: rows 131.5 ... 235.5 px).
FIRST_ANCHOR_CELL = 16
#: Half-width of the local soft-argmax [bins].
WINDOW_BINS = 4
#: Anchors (probability mass) the weaker line needs for a view to report a lane.
MIN_ANCHORS = 3.0
#: Largest weighted RMS residual of the line fit's inliers for a view to report a lane [px].
MAX_FIT_RMS_PX = 4.0
#: Anchors farther than this from the first fit are left out of the second [px].
INLIER_PX = 8.0
#: Half-width of the obstacle row's local soft-argmax [rows].
OBSTACLE_WINDOW_ROWS = 3
#: Nearest the horizon an obstacle's contact row is trained as present [px below it]: 3 px
#: is 98 m on the default rig (f H = 293 px m). Farther cars are a pixel or two tall in the
#: network's 160 x 120 input; they are trained as "no obstacle" (the cognitive map's free
#: lane), not as a guess.
OBSTACLE_MIN_ROWS = 3.0
#: Channels of the backbone's stages (1/2, 1/4, 1/8, fused).
CHANNELS = (16, 32, 64, 48)
#: Fixed-point steps of :meth:`RowAnchorNet.paint_targets` (the side views' rows move a
#: little as the line bends; each step shrinks the row error by about the bend's share).
_BEND_STEPS = 4


def _conv_bn(c_in: int, c_out: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride, padding=dilation, dilation=dilation,
                                   bias=False),
                         nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


def cell_grid(width: int, height: int) -> tuple[int, int]:
    """(rows, columns) of the 1/4-scale cells for a camera image of ``width`` x ``height``."""
    return height // CELL_PX, width // CELL_PX


def anchor_rows(height: int) -> torch.Tensor:
    """Camera rows of the anchors [px] (cell centres, integer-centred pixels)."""
    rows, _ = cell_grid(1, height)
    return torch.arange(FIRST_ANCHOR_CELL, rows, dtype=torch.float32) * CELL_PX + 3.5


def column_centres(width: int) -> torch.Tensor:
    """Camera columns of the bin centres [px]."""
    bin_px = width / COLUMN_BINS
    return torch.arange(COLUMN_BINS, dtype=torch.float32) * bin_px + 0.5 * (bin_px - 1.0)


def obstacle_first_cell(horizons) -> int:
    """The first cell row whose rows can hold a contact point (below every view's horizon)."""
    return int(math.floor(min(horizons) / CELL_PX))


def row_anchor_flops(width: int, height: int) -> float:
    """Floating-point operations of one image through the inference network (2 per
    multiply-add of the convolutions; pooling, biases and activations left out)."""
    w, h = width // INPUT_STRIDE, height // INPUT_STRIDE
    c1, c2, c3, c4 = CHANNELS
    flops = 0.0
    for c_in, c_out, div in ((3, c1, 2), (c1, c2, 4), (c2, c2, 4), (c2, c3, 8), (c3, c3, 8),
                             (c3, c3, 8), (c3 + c2 + 4, c4, 4)):
        flops += 2.0 * (w // div) * (h // div) * c_out * c_in * 9
    cells = (w // 4) * (h // 4)
    flops += 2.0 * cells * c4 * (2 * 4 + 2 + CELL_PX + 2)
    return flops


class RowAnchorNet(nn.Module):
    """Images -> X [px] and the lane / obstacle logits (module notes).

    Parameters
    ----------
    arch : Architecture
        Image size and horizons (``kind="rows"``).
    """

    def __init__(self, arch) -> None:
        super().__init__()
        self.arch = arch
        c1, c2, c3, c4 = CHANNELS
        self.stem = nn.Sequential(_conv_bn(3, c1, 2), _conv_bn(c1, c2, 2), _conv_bn(c2, c2))
        self.context = nn.Sequential(_conv_bn(c2, c3, 2), _conv_bn(c3, c3, dilation=2),
                                     _conv_bn(c3, c3, dilation=4))
        self.fuse = _conv_bn(c3 + c2 + 4, c4)
        self.lanes = nn.Conv2d(c4, 2 * 4 + 2, 1)       # 2 lines x 4 sub-columns, 2 "absent"
        self.obstacle = nn.Conv2d(c4, CELL_PX + 2, 1)  # 8 sub-rows, attention, presence
        self.presence = nn.Linear(c4, 1)
        rows, cols = cell_grid(arch.width, arch.height)
        if COLUMN_BINS != 4 * cols or rows <= FIRST_ANCHOR_CELL:
            raise ValueError(f"the row-anchor network needs 320 x 240 images, got "
                             f"{arch.width} x {arch.height}")
        self.register_buffer("horizon", torch.tensor(arch.horizon_rows, dtype=torch.float32))
        self.register_buffer("rows", anchor_rows(arch.height))
        self.register_buffer("columns", column_centres(arch.width))
        first = obstacle_first_cell(arch.horizon_rows)
        self.obstacle_first_cell = first
        self.register_buffer("obstacle_rows", torch.arange(first * CELL_PX, rows * CELL_PX,
                                                           dtype=torch.float32))
        self.register_buffer("column_coord", torch.linspace(-1.0, 1.0, cols))  # in the weights
        # the view's one-hot and the cell's column, the fused stage's constant input planes
        # (V, 4, rows, cols): a channels-last buffer, so that the concatenation with the
        # features stays channels-last and the fused convolution needs no layout copy
        onehot = torch.eye(3)[:, :, None, None].expand(3, 3, rows, cols)
        column = self.column_coord[None, None, None, :].expand(3, 1, rows, cols)
        self.register_buffer("view_planes", torch.cat([onehot, column], dim=1).contiguous(
            memory_format=torch.channels_last), persistent=False)
        if arch.anchors == "paint":  # derived from the architecture, not stored in the weights
            if np.shape(arch.ground_to_image) != (3, 3, 3):
                raise ValueError("a network with anchors on the paint needs the rig's ground "
                                 "homographies (Architecture.for_rig)")
            h = torch.tensor(arch.ground_to_image, dtype=torch.float64)
            self.register_buffer("ground_to_image", h.float(), persistent=False)
            self.register_buffer("image_to_ground", torch.linalg.inv(h).float(),
                                 persistent=False)

    def heads(self, images: torch.Tensor, views: torch.Tensor) -> dict:
        """The raw heads of (N, 3, 120, 160) images in [0, 1]: ``lanes`` (N, 2, A, 161)
        logits (bins, then "absent"), ``obstacle`` (N, R) row logits and ``presence`` (N, 2)
        (lane, obstacle) logits."""
        x = (images - 0.5) * 4.0
        low = self.stem(x)
        high = F.interpolate(self.context(low), size=low.shape[-2:], mode="bilinear",
                             align_corners=False)
        n, _, rows, cols = low.shape
        f = self.fuse(torch.cat([high, low, self.view_planes[views].to(low.dtype)], dim=1))
        lane = self.lanes(f)
        bins = lane[:, :8].reshape(n, 2, 4, rows, cols).permute(0, 1, 3, 4, 2).reshape(
            n, 2, rows, 4 * cols)
        absent = lane[:, 8:].mean(dim=3, keepdim=True)
        lanes = torch.cat([bins, absent], dim=3)[:, :, FIRST_ANCHOR_CELL:]
        obs = self.obstacle(f)
        attention = torch.softmax(obs[:, CELL_PX:CELL_PX + 1], dim=3)
        per_row = (obs[:, :CELL_PX] * attention).sum(dim=3)            # (N, 8, rows)
        obstacle = per_row.permute(0, 2, 1).reshape(n, rows * CELL_PX)[
            :, self.obstacle_first_cell * CELL_PX:]
        # a car is small: its presence is the soft maximum of a score over the cells below
        # the horizon, not an average over the image
        seen = obs[:, CELL_PX + 1, self.obstacle_first_cell:].flatten(1)
        presence = torch.cat([self.presence(f.mean(dim=(2, 3))),
                              torch.logsumexp(seen, dim=1, keepdim=True)], dim=1)
        return {"lanes": lanes.float(), "obstacle": obstacle.float(),
                "presence": presence.float()}

    def unbend(self, column: torch.Tensor, views: torch.Tensor,
               curvature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Painted-boundary points at the anchor rows -> the same points on the tangent lines.

        Each anchor (``column`` (N, 2, A) [px] at :attr:`rows`) goes to the ground through its
        view's homography, loses the curve's bend kappa x^2 / 2 at its forward distance x in
        the vehicle frame (``curvature`` (N,) [1/m, positive left]) and comes back to the
        image. Returns (columns, rows) (N, 2, A) [px]: points of straight image lines through
        the view's vanishing point. Exact for a curve of constant curvature at small headings
        (the bend of a line at heading psi is kappa x^2 / (2 cos^3 psi)).
        """
        rows = self.rows.expand_as(column)
        x, y = _through(self.image_to_ground[views], column, rows)
        return _through(self.ground_to_image[views], x, y - 0.5 * curvature[:, None, None] * x * x)

    def paint_targets(self, x: torch.Tensor, curvature: torch.Tensor,
                      views: torch.Tensor) -> torch.Tensor:
        """The painted boundaries at the anchor rows (N, 2, A) [px] from labels X (N, 5) [px]
        (the tangent lines at the car) and the road's curvature at the car (N,) [1/m]: the
        inverse of :meth:`unbend`, by fixed-point steps on the tangent line's row."""
        height = float(self.arch.height - 1)
        top = torch.stack([x[:, 0], x[:, 2]], dim=1)[:, :, None]
        bottom = torch.stack([x[:, 1], x[:, 3]], dim=1)[:, :, None]
        rows = self.rows.expand(len(x), 2, -1)
        bend = 0.5 * curvature[:, None, None]
        query = rows
        for _ in range(_BEND_STEPS):
            gx, gy = _through(self.image_to_ground[views], top + (bottom - top) * query / height,
                              query)
            u, r = _through(self.ground_to_image[views], gx, gy + bend * gx * gx)
            query = query + (rows - r)
        return u

    def decode(self, heads: dict, views: torch.Tensor,
               curvature: torch.Tensor | None = None) -> torch.Tensor:
        """Heads -> (N, 7): X [px], lane logit, obstacle logit (module notes); ``curvature``
        (N,) [1/m] straightens a ``"paint"`` network's anchors (None: 0, a straight road)."""
        p = torch.softmax(heads["lanes"], dim=-1)[..., :COLUMN_BINS]  # (N, 2, A, B)
        column, weight = _local_expectation(p, self.columns, WINDOW_BINS)
        horizon = self.horizon[views]
        if self.arch.anchors == "paint":
            kappa = column.new_zeros(len(column)) if curvature is None else curvature.to(
                column.dtype)
            column, rows = self.unbend(column, views, kappa)
            t = rows - horizon[:, None, None]                           # (N, 2, A)
        else:
            t = (self.rows[None, :] - horizon[:, None])[:, None, :]   # (N, 1, A) rows below
        u, slope = _fit_lines(column, weight, t)
        # one refit on the inliers: a confident anchor on the wrong line must not bend both
        inlier = weight * ((column - (u[:, None, None] + slope[:, :, None] * t)).abs()
                           < INLIER_PX).to(weight.dtype)
        u, slope = _fit_lines(column, inlier, t)
        residual = column - (u[:, None, None] + slope[:, :, None] * t)
        mass = inlier.sum(-1)                                                  # (N, 2)
        rms = torch.sqrt((inlier * residual ** 2).sum((1, 2)) / (mass.sum(-1) + 1e-6))
        top = u[:, None] + slope * (0.0 - horizon[:, None])
        bottom = u[:, None] + slope * (float(self.arch.height - 1) - horizon[:, None])
        points = torch.stack([top[:, 0], bottom[:, 0], top[:, 1], bottom[:, 1]], dim=1)
        lane_logit = torch.minimum(torch.minimum(heads["presence"][:, 0],
                                                 mass.min(dim=1).values - MIN_ANCHORS),
                                   MAX_FIT_RMS_PX - rms)
        q = torch.softmax(heads["obstacle"], dim=-1)
        row, _ = _local_expectation(q, self.obstacle_rows, OBSTACLE_WINDOW_ROWS)
        return torch.cat([points, row[:, None], lane_logit[:, None],
                          heads["presence"][:, 1:2]], dim=1)

    def forward(self, images: torch.Tensor, views: torch.Tensor,
                curvature: torch.Tensor | None = None) -> torch.Tensor:
        return self.decode(self.heads(images, views), views, curvature)


def _through(h: torch.Tensor, u: torch.Tensor,
             v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Points (u, v) (N, ...) through homographies ``h`` (N, 3, 3), one per item."""
    shape = (-1,) + (1,) * (u.dim() - 1)  # not len(h): the ONNX graph keeps a dynamic batch
    g = [h[:, i, j].reshape(shape) for i in range(3) for j in range(3)]
    w = g[6] * u + g[7] * v + g[8]
    return (g[0] * u + g[1] * v + g[2]) / w, (g[3] * u + g[4] * v + g[5]) / w


def _fit_lines(column: torch.Tensor, weight: torch.Tensor,
               t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Weighted least squares of two lines c_k = u + a_k t through one point (u at t = 0).

    ``column``, ``weight`` (N, 2, A) and rows below the horizon ``t`` (N, 1, A); returns u
    (N,) and the slopes a (N, 2). For fixed u each slope is a_k = (T_k - S1_k u) / S2_k;
    putting that into the normal equation of u gives
    u = sum_k (X_k - S1_k T_k / S2_k) / sum_k (S0_k - S1_k^2 / S2_k), with S0 = sum w,
    S1 = sum w t, S2 = sum w t^2, X = sum w c, T = sum w t c over the anchors.
    """
    s0 = weight.sum(-1)
    s1 = (weight * t).sum(-1)
    s2 = (weight * t * t).sum(-1) + 1e-3
    sx = (weight * column).sum(-1)
    st = (weight * t * column).sum(-1)
    u = (sx - s1 * st / s2).sum(-1) / ((s0 - s1 * s1 / s2).sum(-1) + 1e-6)
    return u, (st - s1 * u[:, None]) / s2


def _local_expectation(p: torch.Tensor, centres: torch.Tensor,
                       half_width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Expectation of ``centres`` under ``p`` (..., B) within ``half_width`` bins of its
    most likely bin, and the probability mass there."""
    idx = torch.arange(p.shape[-1], device=p.device)
    peak = p.argmax(dim=-1, keepdim=True)
    window = ((idx - peak).abs() <= half_width).to(p.dtype)
    q = p * window
    mass = q.sum(-1)
    return (q * centres).sum(-1) / mass.clamp(min=1e-9), mass


def anchor_targets(x: torch.Tensor, lane: torch.Tensor, rows: torch.Tensor, width: int,
                   height: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The boundary lines of labels X (N, 5) [px] at the anchor rows: columns (N, 2, A) [px]
    and whether each lies in the image (a view with its lane and finite labels)."""
    top = torch.stack([x[:, 0], x[:, 2]], dim=1)[:, :, None]
    bottom = torch.stack([x[:, 1], x[:, 3]], dim=1)[:, :, None]
    c = top + (bottom - top) * (rows / (height - 1.0))[None, None, :]
    inside = lane[:, None, None] & torch.isfinite(c) & (c >= -0.5) & (c <= width - 0.5)
    return torch.nan_to_num(c, nan=0.0), inside


def row_anchor_loss(net: RowAnchorNet, heads: dict, x: torch.Tensor, lane: torch.Tensor,
                    obstacle: torch.Tensor, views: torch.Tensor,
                    curvature: torch.Tensor | None = None, sigma_bins: float = 1.0,
                    l1_weight: float = 0.2, obstacle_weight: float = 1.0) -> torch.Tensor:
    """Training loss of a batch: cross-entropy of the anchors against Gaussian soft targets
    (``sigma_bins``; "absent" where a line leaves the image or the view has no lane) plus
    ``l1_weight`` x the L1 error of the expectation [bins] (UFLDv2's combination, integral
    regression's L1); the same for the obstacle's contact row (obstacles within
    :data:`OBSTACLE_MIN_ROWS` of the horizon count as none); binary cross-entropy of the
    presence logits (the obstacle's only on views with a lane), the obstacle's two terms
    weighted by ``obstacle_weight``. A ``"paint"`` network's anchor targets are the painted
    boundaries (:meth:`RowAnchorNet.paint_targets`, ``curvature`` (N,) [1/m] the road's at the
    car)."""
    width, height = net.arch.width, net.arch.height
    bin_px = width / COLUMN_BINS
    target, inside = anchor_targets(x, lane, net.rows, width, height)
    if net.arch.anchors == "paint":  # the same lines, bent as the paint is
        if curvature is None:
            raise ValueError("anchors on the paint are trained with the road's curvature")
        paint = net.paint_targets(torch.nan_to_num(x, nan=0.0), curvature, views)
        inside = inside & torch.isfinite(paint) & (paint >= -0.5) & (paint <= width - 0.5)
        target = torch.where(inside, paint, torch.zeros_like(paint))
    lanes = heads["lanes"]
    logp = torch.log_softmax(lanes, dim=-1)
    soft = torch.exp(-0.5 * ((net.columns - target[..., None]) / (sigma_bins * bin_px)) ** 2)
    soft = soft / soft.sum(-1, keepdim=True).clamp(min=1e-9)
    inside_f = inside.float()[..., None]
    full = torch.cat([soft * inside_f, 1.0 - inside_f], dim=-1)
    ce = -(full * logp).sum(-1).mean()
    expectation = (torch.softmax(lanes[..., :COLUMN_BINS], -1) * net.columns).sum(-1)
    l1 = ((expectation - target).abs() / bin_px * inside.float()).sum() / inside.float().sum(
    ).clamp(min=1.0)
    seen = lane & torch.isfinite(x[:, 4])
    horizon = net.horizon[views]
    near = obstacle & seen & (torch.nan_to_num(x[:, 4], nan=0.0) - horizon >= OBSTACLE_MIN_ROWS)
    has_obs = near.float()
    rows = net.obstacle_rows
    row_t = torch.nan_to_num(x[:, 4], nan=0.0).clamp(float(rows[0]), float(rows[-1]))
    o_logp = torch.log_softmax(heads["obstacle"], dim=-1)
    o_soft = torch.exp(-0.5 * ((rows - row_t[:, None]) / sigma_bins) ** 2)
    o_soft = o_soft / o_soft.sum(-1, keepdim=True).clamp(min=1e-9)
    o_ce = -(o_soft * o_logp).sum(-1)
    o_exp = (torch.softmax(heads["obstacle"], -1) * rows).sum(-1)
    o_loss = ((o_ce + l1_weight * (o_exp - row_t).abs()) * has_obs).sum() / has_obs.sum(
    ).clamp(min=1.0)
    lane_f = lane.float()
    presence = F.binary_cross_entropy_with_logits(heads["presence"][:, 0], lane_f)
    obs_bce = (F.binary_cross_entropy_with_logits(heads["presence"][:, 1], has_obs,
                                                  reduction="none") * lane_f).sum() / (
        lane_f.sum().clamp(min=1.0))
    return ce + l1_weight * l1 + presence + obstacle_weight * (o_loss + obs_bce)
