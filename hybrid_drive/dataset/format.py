"""The on-disk format of a data set (RVD-like, paper sec. IV-B), its validation and a reader.

A data set is a folder::

    DIR/meta.json            format name and version, calibration, generator settings
                             (a recording may instead hold only calibration.json)
    DIR/frames.parquet       one row per frame (a recording may use frames.csv)
    DIR/images/*.png         the three views of every frame (any relative paths work)
    DIR/masks/*.png          free-space masks, 0 / 255 (optional)

Columns of the table (:data:`IMAGE_COLUMNS` are required, the rest optional):

- ``image_left``, ``image_middle``, ``image_right``: image paths relative to DIR;
- ``mask_left``, ``mask_middle``, ``mask_right``: free-space mask paths;
- per view V in left / middle / right, the paper's X and its flags: ``V_p_lt``, ``V_p_lb``,
  ``V_p_rt``, ``V_p_rb``, ``V_p_o`` [px], ``V_lane`` (the view's lane exists), ``V_obstacle``
  (an obstacle is in that lane; ``V_p_o`` is then its contact row, else the horizon row).
  Either all 21 label columns are present or none (an unlabelled recording);
- vehicle states: ``t`` [s], ``speed`` [m/s], ``yaw_rate`` [rad/s], ``steer`` (road wheel)
  [rad], ``lat_accel`` [m/s^2], ``x``, ``y`` [m], ``yaw`` [rad], ``s``, ``d`` [m], ``heading``
  (relative to the lane) [rad], ``lateral_offset`` (to the ego-lane centre) [m], ``lane_index``,
  ``lane_width`` [m], ``curvature`` [1/m];
- the driver's actions: ``steering_wheel`` [rad], ``accelerator`` and ``brake`` (0..1);
- the cognitive map of the drive: ``d_m_left`` ... ``d_r_right`` [m], ``o_c``, ``o_l``,
  ``o_r`` [m] (inf: clear);
- bookkeeping: ``frame``, ``sequence`` (drive id), ``scene_class``, ``condition``,
  ``augmented`` (a recovery view synthesised by viewpoint transformation),
  ``augment_lateral_m`` and ``augment_yaw_rad`` (its displacement of the car, left positive),
  ``plant`` (the simulated car that drove the frame: ``kinematic``, ``dynamic`` or
  ``nonlinear``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..camera import VIEWS, CameraRig
from ..geometry import LABEL_NAMES

FORMAT_NAME = "hybrid-drive-rvd"
FORMAT_VERSION = 1
IMAGE_COLUMNS = tuple(f"image_{v}" for v in VIEWS)
MASK_COLUMNS = tuple(f"mask_{v}" for v in VIEWS)
LABEL_COLUMNS = tuple(f"{v}_{name}" for v in VIEWS for name in LABEL_NAMES + ("lane", "obstacle"))
STATE_COLUMNS = ("t", "speed", "yaw_rate", "steer", "lat_accel", "x", "y", "yaw", "s", "d",
                 "heading", "lateral_offset", "lane_index", "lane_width", "curvature")
ACTION_COLUMNS = ("steering_wheel", "accelerator", "brake")
MAP_COLUMNS = ("d_m_left", "d_m_right", "d_l_left", "d_l_right", "d_r_left", "d_r_right", "o_c",
               "o_l", "o_r")
#: How far outside the image an extended boundary line may cross the top/bottom row, in image
#: widths, before the label counts as malformed.
LINE_RANGE_WIDTHS = 8.0


class DatasetError(ValueError):
    """A data set or recording that cannot be read; the message names what is wrong."""


@dataclass
class Recording:
    """A validated data set or recording.

    Attributes
    ----------
    root : Path
    table : dict of numpy.ndarray
        Columns of the frame table.
    rig : CameraRig
        Calibration.
    meta : dict
        Content of ``meta.json`` (empty for a recording without one).
    labelled : bool
        The table has the label columns.
    """

    root: Path
    table: dict
    rig: CameraRig
    meta: dict
    labelled: bool

    def __len__(self) -> int:
        return len(self.table[IMAGE_COLUMNS[0]])

    def labels(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x (3, 5) [px], lane (3,), obstacle (3,)) of a frame; NaN / False if unlabelled."""
        if not self.labelled:
            return np.full((3, 5), np.nan), np.zeros(3, bool), np.zeros(3, bool)
        x = np.array([[self.table[f"{v}_{n}"][index] for n in LABEL_NAMES] for v in VIEWS],
                     dtype=float)
        lane = np.array([bool(self.table[f"{v}_lane"][index]) for v in VIEWS])
        obstacle = np.array([bool(self.table[f"{v}_obstacle"][index]) for v in VIEWS])
        return x, lane, obstacle

    def images(self, index: int) -> np.ndarray:
        """The three views of a frame, (3, height, width, 3) uint8 BGR."""
        width, height = self.rig.image_size
        out = np.empty((3, height, width, 3), dtype=np.uint8)
        for i, col in enumerate(IMAGE_COLUMNS):
            out[i] = self._read(self.table[col][index], cv2.IMREAD_COLOR, (height, width, 3))
        return out

    def masks(self, index: int) -> np.ndarray | None:
        """Free-space masks of a frame, (3, height, width) uint8 0/1, or None if not recorded."""
        if MASK_COLUMNS[0] not in self.table:
            return None
        width, height = self.rig.image_size
        return np.stack([self._read(self.table[c][index], cv2.IMREAD_GRAYSCALE,
                                    (height, width)) > 127 for c in MASK_COLUMNS]).astype(np.uint8)

    def verify_images(self, progress: bool = False) -> None:
        """Decode every image and mask once; ``DatasetError`` names the first bad file."""
        from tqdm import tqdm

        for i in tqdm(range(len(self)), desc="images", unit="frame", disable=not progress):
            self.images(i)
            self.masks(i)

    def row(self, index: int) -> dict:
        """All table values of a frame."""
        return {k: v[index].item() if hasattr(v[index], "item") else v[index]
                for k, v in self.table.items()}

    def _read(self, rel: str, flag: int, shape: tuple) -> np.ndarray:
        path = self.root / rel
        img = cv2.imread(str(path), flag)
        if img is None:
            raise DatasetError(f"cannot read image {path} (missing or not an image)")
        if img.shape != shape:
            raise DatasetError(f"image {path} is {img.shape[1]}x{img.shape[0]}, the calibration "
                               f"says {shape[1]}x{shape[0]}")
        return img


def _read_table(root: Path) -> dict:
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    parquet, csv = root / "frames.parquet", root / "frames.csv"
    try:
        if parquet.exists():
            table = pq.read_table(parquet)
        elif csv.exists():
            table = pacsv.read_csv(csv)
        else:
            raise DatasetError(f"{root} has no frames.parquet or frames.csv")
    except pa.ArrowInvalid as exc:
        raise DatasetError(f"the frame table of {root} is malformed: {exc}") from None
    return {name: table.column(name).to_numpy(zero_copy_only=False)
            for name in table.column_names}


def _read_rig(root: Path) -> tuple[CameraRig, dict]:
    meta_path, calib_path = root / "meta.json", root / "calibration.json"
    meta: dict = {}
    try:
        if meta_path.exists():
            meta = json.loads(meta_path.read_text())
            if not isinstance(meta, dict):
                raise DatasetError(f"{meta_path} must hold a JSON object")
            if meta.get("format", FORMAT_NAME) != FORMAT_NAME:
                raise DatasetError(f"{meta_path}: format {meta.get('format')!r} is not "
                                   f"{FORMAT_NAME!r}")
            if meta.get("version", FORMAT_VERSION) > FORMAT_VERSION:
                raise DatasetError(f"{meta_path}: version {meta['version']} is newer than this "
                                   f"reader ({FORMAT_VERSION})")
        if "calibration" in meta:
            calibration = meta["calibration"]
        elif calib_path.exists():
            calibration = json.loads(calib_path.read_text())
        else:
            raise DatasetError(f"{root} has no calibration (meta.json or calibration.json)")
    except json.JSONDecodeError as exc:
        raise DatasetError(f"a JSON file of {root} is malformed: {exc}") from None
    try:
        return CameraRig.from_dict(calibration), meta
    except ValueError as exc:
        raise DatasetError(f"{root}: {exc}") from None


def open_dataset(root: Path, check_files: bool = True) -> Recording:
    """Open and validate a data set or a user's recording.

    Parameters
    ----------
    root : Path
    check_files : bool
        Check that every image (and mask) file exists.

    Returns
    -------
    Recording

    Raises
    ------
    DatasetError
        Naming what is missing or malformed: the folder, the calibration, the table, its
        columns, label values out of the image, or image files.
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root} is not a folder")
    rig, meta = _read_rig(root)
    table = _read_table(root)
    missing = [c for c in IMAGE_COLUMNS if c not in table]
    if missing:
        raise DatasetError(f"the frame table lacks the column(s) {', '.join(missing)}")
    n = len(table[IMAGE_COLUMNS[0]])
    if n == 0:
        raise DatasetError(f"the frame table of {root} has no rows")
    present = [c for c in LABEL_COLUMNS if c in table]
    if present and len(present) != len(LABEL_COLUMNS):
        lacking = [c for c in LABEL_COLUMNS if c not in table]
        raise DatasetError(f"the frame table has some label columns but lacks "
                           f"{', '.join(lacking[:6])}{' ...' if len(lacking) > 6 else ''}")
    masks = [c for c in MASK_COLUMNS if c in table]
    if masks and len(masks) != 3:
        raise DatasetError(f"the frame table has {', '.join(masks)} but not all three mask columns")
    labelled = bool(present)
    if labelled:
        _check_labels(table, rig)
    for col in set(STATE_COLUMNS + ACTION_COLUMNS + MAP_COLUMNS) & set(table):
        if not np.issubdtype(np.asarray(table[col]).dtype, np.number):
            raise DatasetError(f"column {col} must be numeric, got {table[col].dtype}")
    for col in IMAGE_COLUMNS + tuple(masks):
        values = table[col]
        for i, rel in enumerate(values):
            if not isinstance(rel, str) or not rel:
                raise DatasetError(f"row {i}: {col} is not a file path ({rel!r})")
            if Path(rel).is_absolute() or ".." in Path(rel).parts:
                raise DatasetError(f"row {i}: {col} = {rel!r} must be a path inside {root}")
        if check_files:
            absent = [rel for rel in values if not (root / rel).is_file()]
            if absent:
                raise DatasetError(f"{len(absent)} file(s) of column {col} are missing, e.g. "
                                   f"{root / absent[0]}")
    return Recording(root, table, rig, meta, labelled)


def _check_labels(table: dict, rig: CameraRig) -> None:
    width, height = rig.image_size
    for v, cam in zip(VIEWS, rig.cameras):
        lane = np.asarray(table[f"{v}_lane"])
        obstacle = np.asarray(table[f"{v}_obstacle"])
        for flag, values in ((f"{v}_lane", lane), (f"{v}_obstacle", obstacle)):
            if not (values.dtype == bool or np.isin(values, (0, 1)).all()):
                raise DatasetError(f"column {flag} must hold booleans (0/1)")
        lane = lane.astype(bool)
        for name in ("p_lt", "p_lb", "p_rt", "p_rb"):
            col = np.asarray(table[f"{v}_{name}"], dtype=float)
            bad = lane & np.isfinite(col) & (np.abs(col - 0.5 * width)
                                             > LINE_RANGE_WIDTHS * width)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise DatasetError(f"row {i}: {v}_{name} = {col[i]:g} px is out of the image "
                                   f"(more than {LINE_RANGE_WIDTHS:g} image widths away)")
        p_o = np.asarray(table[f"{v}_p_o"], dtype=float)
        bad = lane & obstacle.astype(bool) & ~((p_o >= cam.horizon_row - 1e-6)
                                               & (p_o <= height - 1 + 1e-6))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DatasetError(f"row {i}: {v}_p_o = {p_o[i]:g} px is out of the image below the "
                               f"horizon (rows {cam.horizon_row:g} .. {height - 1})")
