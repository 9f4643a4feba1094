"""Synthetic camera images of the simulated road (OpenCV), for every view of the rig.

A frame is drawn back to front with ``cv2.fillPoly`` at sub-pixel precision: sky and verge, the
road surface, cast shadows, the solid and dashed markings of every boundary, then buildings,
poles and vehicles (boxes with rear window, roof and tail lights), nearest last. All points of a
frame are projected in one vectorised step per camera. The condition is applied last (contrast,
glare, rain streaks, snow flakes, fog by ground depth, headlight fall-off at night) with cached
layers, plus sensor noise. A frame is a pure function of the scene, the scenery and the
generator passed in: same seed, same pixels.

Markings are 0.15 m wide; dashes follow China's GB 5768 (6 m dash, 9 m gap on highways; 2 m,
4 m in towns) -- recalled values, a documented choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera, CameraRig
from .labels import camera_station, ground_stations
from .scene import Scene, SceneVehicle
from .scenery import Scenery, make_scenery

_SHIFT = 4
_SCALE = float(1 << _SHIFT)
MARKING_WIDTH_M = 0.15
#: (dash, period) of dashed markings per scene class [m].
DASHES = {"highway": (6.0, 15.0), "moderate_urban": (2.0, 6.0), "heavy_urban": (2.0, 6.0)}
ROAD_RANGE_M = 200.0
_UP = np.array([0.0, 0.0, 1.0, 1.0])  # z pattern of an upright quad (bottom edge first)
_NOISE_OFFSET = 40.0  # grey levels; the noise texture is stored shifted by this
#: Per condition: contrast and brightness of the final pass (cloudy, rain and snow are flat).
_CONTRAST = {"clear": (1.0, 0.0), "illumination": (1.1, 0.0), "cloudy": (0.75, 35.0),
             "rain": (0.8, 15.0), "snow": (0.8, 40.0), "night": (1.0, 0.0), "fog": (1.0, 0.0)}
_MIN_QUAD_PX = 0.75  # quads smaller than this across are not drawn
_DETAIL_RANGE_M = 40.0  # vehicles farther than this are drawn as side, rear and tail lights
MARKING_RANGE_M = 120.0
_NEAR_SPLIT_M = 8.0  # marking pieces that start this close to the camera are cut into 1 m
SCENERY_RANGE_M = 150.0


@dataclass(frozen=True)
class _Palette:
    sky_top: tuple
    sky_bottom: tuple
    verge: tuple
    asphalt: tuple
    marking: tuple


def _palette(scene_class: str, condition: str) -> _Palette:
    verge = (70, 125, 85) if scene_class == "highway" else (150, 150, 145)
    sky_top, sky_bottom = (225, 180, 110), (250, 225, 190)
    asphalt, marking = (95, 95, 95), (235, 235, 235)
    if condition in ("cloudy", "fog"):
        sky_top, sky_bottom = (190, 190, 190), (215, 215, 215)
    elif condition == "rain":
        sky_top, sky_bottom, asphalt = (140, 140, 140), (170, 170, 170), (75, 75, 78)
    elif condition == "snow":
        sky_top, sky_bottom, verge = (205, 205, 205), (225, 225, 225), (235, 235, 240)
        asphalt = (110, 110, 115)
    elif condition == "night":
        sky_top, sky_bottom = (25, 12, 8), (45, 30, 25)
    return _Palette(sky_top, sky_bottom, verge, asphalt, marking)


def _blend(a: tuple, b: tuple, t: float) -> tuple:
    return tuple(int(round((1 - t) * x + t * y)) for x, y in zip(a, b))


class Renderer:
    """Draws the three views of a :class:`~hybrid_drive.sim.scene.Scene`.

    Parameters
    ----------
    rig : CameraRig
    scenery : Scenery
        Scene class, condition and the world-fixed scenery (its ``traffic`` must also be among
        the scene's vehicles to be drawn; the renderer draws what the scene holds).
    noise_sigma : float
        Standard deviation of the Gaussian sensor noise [grey levels]; night triples it.
    """

    def __init__(self, rig: CameraRig, scenery: Scenery, noise_sigma: float = 3.0) -> None:
        self.rig = rig
        self.scenery = scenery
        self.palette = _palette(scenery.scene_class, scenery.condition)
        width, height = rig.image_size
        self.size = (width, height)
        cond = scenery.condition
        self._backgrounds = [self._background(cam) for cam in rig.cameras]
        sigma = noise_sigma * (3.0 if cond == "night" else 1.0)
        rng = np.random.default_rng(12345)  # fixed texture: per-frame randomness picks crops
        # one texture holds the sensor noise (offset by _NOISE_OFFSET, so that it can go
        # negative) and the rain or snow: the condition pass adds a crop of it in one operation
        noise = np.clip(rng.normal(0, sigma, (2 * height, 2 * width, 1)), -_NOISE_OFFSET,
                        _NOISE_OFFSET)
        texture = np.repeat(noise + _NOISE_OFFSET, 3, axis=2)
        weather = self._weather_layer(rng, cond)
        if weather is not None:
            texture = texture + weather
        self._texture = np.clip(texture, 0, 255).astype(np.uint8)
        self._fog = [self._fog_layers(cam) for cam in rig.cameras] if cond == "fog" else None
        self._night = [self._headlights(cam) for cam in rig.cameras] if cond == "night" else None
        self._glare = self._glare_blob() if cond == "illumination" else None
        self._dash = DASHES[scenery.scene_class]

    # --- cached layers ---------------------------------------------------------------------
    def _background(self, cam: Camera) -> np.ndarray:
        width, height = self.size
        p = self.palette
        img = np.empty((height, width, 3), dtype=np.uint8)
        horizon = int(np.clip(math.ceil(cam.horizon_row), 0, height))
        t = np.linspace(0.0, 1.0, max(horizon, 1))[:, None]
        sky = (1 - t) * np.array(p.sky_top) + t * np.array(p.sky_bottom)
        img[:horizon] = sky[:horizon, None, :].astype(np.uint8)
        img[horizon:] = p.verge
        return img

    def _weather_layer(self, rng: np.random.Generator, cond: str) -> np.ndarray | None:
        width, height = self.size
        if cond not in ("rain", "snow"):
            return None
        layer = np.zeros((2 * height, 2 * width, 3), dtype=np.uint8)
        if cond == "rain":
            for _ in range(500):
                x, y = rng.integers(0, 2 * width), rng.integers(0, 2 * height)
                length = int(rng.integers(6, 16))
                cv2.line(layer, (int(x), int(y)), (int(x - 2), int(y + length)),
                         (70, 70, 70), 1, cv2.LINE_AA)
        else:
            for _ in range(900):
                x, y = rng.integers(0, 2 * width), rng.integers(0, 2 * height)
                cv2.circle(layer, (int(x), int(y)), int(rng.integers(1, 3)), (180, 180, 180), -1,
                           cv2.LINE_AA)
        return layer

    def _rows(self, cam: Camera) -> np.ndarray:
        height = self.size[1]
        rows = np.arange(height, dtype=float)
        depth = np.array([cam.ground_depth_of_row(r) for r in rows])
        return depth

    def _fog_layers(self, cam: Camera) -> tuple[np.ndarray, np.ndarray]:
        """(keep, add): the image becomes image * keep / 255 + add; fog by ground depth."""
        width = self.size[0]
        depth = np.minimum(self._rows(cam), 1e4)
        a = 1.0 - np.exp(-depth / 60.0)  # visibility about 180 m
        keep = np.repeat(((1 - a) * 255)[:, None], width, axis=1).astype(np.uint8)
        add = np.repeat((a * 200)[:, None], width, axis=1).astype(np.uint8)
        return cv2.merge([keep] * 3), cv2.merge([add] * 3)

    def _headlights(self, cam: Camera) -> np.ndarray:
        """Multiplicative night mask: low ambient light, headlight cone fading with distance."""
        width, height = self.size
        depth = self._rows(cam)
        k = cam.intrinsics
        cols = (np.arange(width) - k.cx) / k.f
        lateral = depth[:, None] * cols[None, :]
        beam = np.exp(-(lateral / 3.0) ** 2) * np.clip(25.0 / np.maximum(depth, 1.0), 0, 1)[:, None]
        beam = np.where(np.isfinite(depth)[:, None], beam, 0.0)
        mask = np.clip(0.22 + 0.9 * beam, 0, 1) * 255
        return cv2.merge([mask.astype(np.uint8)] * 3)

    def _glare_blob(self) -> np.ndarray:
        size = 161
        yy, xx = np.mgrid[:size, :size] - size // 2
        blob = 150 * np.exp(-(xx ** 2 + yy ** 2) / (2 * 28.0 ** 2))
        return cv2.merge([blob.astype(np.uint8)] * 3)

    # --- frame -----------------------------------------------------------------------------
    def render(self, scene: Scene, rng: np.random.Generator) -> np.ndarray:
        """The three images of ``scene``, (3, height, width, 3) uint8 BGR, views left-middle-right.

        Parameters
        ----------
        scene : Scene
        rng : numpy.random.Generator
            Per-frame randomness (noise and weather crops, brightness jitter).
        """
        width, height = self.size
        out = np.empty((3, height, width, 3), dtype=np.uint8)
        prims = self._primitives(scene)
        pts = prims.pop("points")
        gain = float(rng.uniform(0.9, 1.1))
        for i, cam in enumerate(self.rig.cameras):
            img = self._backgrounds[i].copy()
            u, v, depth = cam.project(pts)
            uv = np.empty((u.size, 2), dtype=np.int32)
            with np.errstate(invalid="ignore"):
                uv[:, 0] = np.clip(u * _SCALE, -2**24, 2**24)
                uv[:, 1] = np.clip(v * _SCALE, -2**24, 2**24)
            self._draw(img, uv, depth, prims, cam, scene)
            self._condition(img, i, cam, scene, rng, gain)
            out[i] = img
        return out

    def _primitives(self, scene: Scene) -> dict:
        """All points of the frame in the vehicle frame, and how to draw them.

        Everything is gathered as Frenet points first and converted in one call; standing
        objects (buildings, poles, vehicle faces) are quads in drawing order (far to near).
        """
        road, sc = scene.road, self.scenery
        w, lanes = road.lane_width, road.lanes
        s_cam = camera_station(scene, self.rig.middle)
        parts_s: list[np.ndarray] = []
        parts_d: list[np.ndarray] = []
        parts_z: list[np.ndarray] = []
        count = 0

        def add(s, d, z=0.0) -> slice:
            nonlocal count
            s = np.asarray(s, dtype=float)
            parts_s.append(s.ravel())
            parts_d.append(np.broadcast_to(np.asarray(d, dtype=float), s.shape).ravel())
            parts_z.append(np.broadcast_to(np.asarray(z, dtype=float), s.shape).ravel())
            sl = slice(count, count + s.size)
            count += s.size
            return sl

        stations = ground_stations(s_cam - 1.5, s_cam + ROAD_RANGE_M)
        road_sl = add(np.concatenate([stations, stations[::-1]]),
                      np.concatenate([np.full(stations.size, lanes * w + 0.3),
                                      np.full(stations.size, -0.3)]))
        shadow_sl = None
        if len(sc.shadows):
            near = (sc.shadows[:, 1] > s_cam - 2) & (sc.shadows[:, 0] < s_cam + SCENERY_RANGE_M)
            sh = sc.shadows[near]
            if len(sh):
                shadow_sl = add(sh[:, [0, 1, 1, 0]], sh[:, [2, 2, 3, 3]])
        half = 0.5 * MARKING_WIDTH_M
        dash, period = self._dash
        quads_s, quads_d = [], []
        lo, hi = s_cam - 2.0, s_cam + MARKING_RANGE_M
        for k, kind in enumerate(road.markings):
            ln, pd = (4.98, 5.0) if kind == "solid" else (dash, period)
            n = np.arange(math.floor(lo / pd), math.ceil(hi / pd))
            if sc.missing_dash_fraction > 0:
                n = n[_hash(n, k) >= sc.missing_dash_fraction]
            a, b = _near_split(n * pd, n * pd + ln, s_cam)
            quads_s.append(np.stack([a, b, b, a], axis=1))
            d = k * w
            quads_d.append(np.tile([d - half, d - half, d + half, d + half], (a.size, 1)))
        marking_sl = add(np.concatenate(quads_s), np.concatenate(quads_d))

        # standing quads (buildings, poles, vehicle faces), each with the distance of its
        # object for the painter's order; a stable sort keeps the faces of one vehicle in order
        keys, qs, qd, qz, cols = [], [], [], [], []
        b = sc.buildings
        if len(b):
            b = b[(b[:, 1] > s_cam) & (b[:, 0] < s_cam + SCENERY_RANGE_M)]
            keys.append(np.maximum(b[:, 0], s_cam) - s_cam + 20.0)
            qs.append(b[:, [0, 1, 1, 0]])
            qd.append(np.repeat(b[:, 2:3], 4, axis=1))
            qz.append(b[:, 3:4] * _UP)
            cols.append(np.stack([b[:, 4], b[:, 4], np.minimum(255.0, 1.05 * b[:, 4])], axis=1))
        pl = sc.poles
        if len(pl):
            pl = pl[(pl[:, 0] > s_cam) & (pl[:, 0] < s_cam + SCENERY_RANGE_M)]
            keys.append(pl[:, 0] - s_cam)
            qs.append(np.repeat(pl[:, 0:1], 4, axis=1))
            qd.append(pl[:, 1:2] + np.array([-0.1, 0.1, 0.1, -0.1]))
            qz.append(pl[:, 2:3] * _UP)
            cols.append(np.full((len(pl), 3), 70.0))
        vehicles = [v for v in tuple(scene.vehicles) + tuple(sc.parked)
                    if v.s + 0.5 * v.length_m > s_cam + 1.0 and v.s < s_cam + SCENERY_RANGE_M]
        if vehicles:
            key, s4, d4, z4, col = self._vehicle_quads(vehicles, scene.d, s_cam)
            keys.append(key)
            qs.append(s4)
            qd.append(d4)
            qz.append(z4)
            cols.append(col)
        standing_sl, colours = None, np.zeros((0, 3))
        if keys:
            order = np.argsort(-np.concatenate(keys), kind="stable")
            standing_sl = add(np.concatenate(qs)[order], np.concatenate(qd)[order],
                              np.concatenate(qz)[order])
            colours = np.concatenate(cols)[order]
        points = scene.frenet_to_vehicle(np.concatenate(parts_s), np.concatenate(parts_d),
                                         np.concatenate(parts_z))
        return {"points": points, "road": road_sl, "shadows": shadow_sl, "markings": marking_sl,
                "standing": standing_sl, "colours": colours}

    def _vehicle_quads(self, vehicles: list[SceneVehicle], ego_d: float, s_cam: float):
        """Quads of vehicles in drawing order per vehicle: shadow, near side, roof, and when the
        rear is in view the rear, rear window and two tail lights (beyond
        :data:`_DETAIL_RANGE_M` only the side, the rear and the tail lights).

        Returns per quad: sort key (the vehicle's rear distance), s, d, z (each (n, 4)) and
        colour (n, 3).
        """
        arr = np.array([(v.s, v.d, v.length_m, v.width_m, v.height_m, *v.colour)
                        for v in vehicles], dtype=float)
        s, d, length, width, h = arr[:, :5].T
        body = arr[:, 5:8]
        rear, front = s - 0.5 * length, s + 0.5 * length
        d0, d1 = d - 0.5 * width, d + 0.5 * width
        side = np.where(d < ego_d, d1, d0)
        r = np.maximum(rear, s_cam + 1.0)
        rr = np.repeat(rear[:, None], 4, axis=1)
        one = np.ones(4)
        n = len(vehicles)
        qs = np.stack([
            np.stack([rear - 0.3, front + 0.3, front + 0.3, rear - 0.3], 1),
            np.stack([r, front, front, r], 1),
            np.stack([r, front - 0.5, front - 0.5, r], 1), rr, rr, rr, rr], axis=1)
        qd = np.stack([
            np.stack([d0 - 0.2, d0 - 0.2, d1 + 0.2, d1 + 0.2], 1), side[:, None] * one,
            np.stack([d0, d0, d1, d1], 1), np.stack([d1, d0, d0, d1], 1),
            np.stack([d1 - 0.15, d0 + 0.15, d0 + 0.25, d1 - 0.25], 1),
            np.stack([d1 - 0.1, d1 - 0.35, d1 - 0.35, d1 - 0.1], 1),
            np.stack([d0 + 0.35, d0 + 0.1, d0 + 0.1, d0 + 0.35], 1)], axis=1)
        hz = h[:, None]
        qz = np.stack([np.zeros((n, 4)), hz * _UP, hz * one, hz * _UP,
                       hz * np.array([0.62, 0.62, 0.95, 0.95]),
                       hz * np.array([0.45, 0.45, 0.6, 0.6]),
                       hz * np.array([0.45, 0.45, 0.6, 0.6])], axis=1)
        tail = np.array((40.0, 40.0, 255.0) if self.scenery.condition == "night"
                        else (30.0, 30.0, 200.0))
        col = np.stack([np.full((n, 3), 25.0), body * 0.55, body * 0.75 + 64, body,
                        np.full((n, 3), [45.0, 35.0, 35.0]), np.tile(tail, (n, 1)),
                        np.tile(tail, (n, 1))], axis=1)
        keep = np.ones((n, 7), dtype=bool)
        keep[:, 3:] = (rear >= s_cam + 1.0)[:, None]  # the rear only when it is in front
        # level of detail: a few pixels across, shadow, roof and rear window are not seen
        far = rear - s_cam > _DETAIL_RANGE_M
        keep[far, 0] = keep[far, 2] = keep[far, 4] = False
        key = np.repeat((rear - s_cam)[:, None], 7, axis=1)
        return key[keep], qs[keep], qd[keep], qz[keep], col[keep]

    def _draw(self, img: np.ndarray, uv: np.ndarray, depth: np.ndarray, prims: dict,
              cam: Camera, scene: Scene) -> None:
        p, sc = self.palette, self.scenery
        road = prims["road"]
        keep = depth[road] > 0.3
        if keep.sum() >= 3:
            cv2.fillPoly(img, [uv[road][keep]], p.asphalt, cv2.LINE_8, _SHIFT)
        quads = self._visible_quads(uv, depth, prims["markings"])
        if quads is not None:
            cv2.fillPoly(img, uv[prims["markings"]].reshape(-1, 4, 2)[quads],
                         _blend(p.marking, p.asphalt, sc.marking_wear), cv2.LINE_8, _SHIFT)
        if prims["shadows"] is not None:
            quads = self._visible_quads(uv, depth, prims["shadows"])
            if quads is not None:
                mask = np.zeros(img.shape[:2], dtype=np.uint8)
                cv2.fillPoly(mask, uv[prims["shadows"]].reshape(-1, 4, 2)[quads], 255,
                             cv2.LINE_8, _SHIFT)
                cv2.subtract(img, (45, 45, 45, 0), dst=img, mask=mask)
        sl = prims["standing"]
        if sl is None:
            return
        quads = self._visible_quads(uv, depth, sl)
        if quads is None:
            return
        all_quads = uv[sl].reshape(-1, 4, 2)
        colours = prims["colours"]
        # one fillPoly per run of equal colour keeps the painter's order
        drawn, cols = all_quads[quads], colours[quads]
        starts = np.flatnonzero(np.concatenate([[True], (cols[1:] != cols[:-1]).any(axis=1)]))
        stops = np.append(starts[1:], len(drawn)).tolist()
        listed = cols.tolist()
        for a, b in zip(starts.tolist(), stops):
            cv2.fillPoly(img, drawn[a:b], listed[a], cv2.LINE_8, _SHIFT)

    def _visible_quads(self, uv: np.ndarray, depth: np.ndarray, sl: slice) -> np.ndarray | None:
        """Mask of the quads in ``sl`` that are in front of the camera and touch the image."""
        width, height = self.size
        q = uv[sl].reshape(-1, 4, 2)
        ok = (depth[sl].reshape(-1, 4) > 0.3).all(axis=1)
        lo, hi = q.min(axis=1), q.max(axis=1)
        ok &= (hi[:, 0] >= 0) & (lo[:, 0] < width * _SCALE) & (hi[:, 1] >= 0)
        ok &= lo[:, 1] < height * _SCALE
        ok &= (hi - lo).max(axis=1) >= _MIN_QUAD_PX * _SCALE
        return ok if ok.any() else None

    def _condition(self, img: np.ndarray, i: int, cam: Camera, scene: Scene,
                   rng: np.random.Generator, gain: float) -> None:
        cond = self.scenery.condition
        if cond == "rain":
            cv2.blur(img, (3, 3), dst=img)
        elif cond == "fog":
            keep, add = self._fog[i]
            cv2.multiply(img, keep, dst=img, scale=1 / 255)
            cv2.add(img, add, dst=img)
        elif cond == "night":
            cv2.multiply(img, self._night[i], dst=img, scale=1 / 255)
        elif cond == "illumination":
            rel = (self.scenery.sun_azimuth - scene.yaw - cam.extrinsics.yaw_rad + math.pi) % (
                2 * math.pi) - math.pi
            if abs(rel) < 0.7:  # the sun is in view: glare near the horizon
                k = cam.intrinsics
                self._add_blob(img, int(k.cx - k.f * math.tan(rel)), int(cam.horizon_row - 25))
        alpha, beta = _CONTRAST[cond]
        # contrast, brightness jitter, sensor noise and rain / snow in one pass
        cv2.addWeighted(img, alpha * gain, self._crop(self._texture, rng), 1.0,
                        beta - _NOISE_OFFSET, dst=img)

    def _crop(self, layer: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        width, height = self.size
        x0 = int(rng.integers(0, layer.shape[1] - width + 1))
        y0 = int(rng.integers(0, layer.shape[0] - height + 1))
        return layer[y0:y0 + height, x0:x0 + width]

    def _add_blob(self, img: np.ndarray, cx: int, cy: int) -> None:
        blob = self._glare
        r = blob.shape[0] // 2
        height, width = img.shape[:2]
        x0, x1 = max(cx - r, 0), min(cx + r + 1, width)
        y0, y1 = max(cy - r, 0), min(cy + r + 1, height)
        if x0 < x1 and y0 < y1:
            roi = img[y0:y1, x0:x1]
            cv2.add(roi, blob[y0 - cy + r:y1 - cy + r, x0 - cx + r:x1 - cx + r], dst=roi)


def _near_split(a: np.ndarray, b: np.ndarray, s_cam: float) -> tuple[np.ndarray, np.ndarray]:
    """Marking pieces (a, b) with the ones near the camera cut into 1 m pieces from 1 m ahead.

    A quad with a corner behind the camera plane is not drawn; near the camera short pieces
    keep that from hiding the visible part of a long dash (the ground nearer than the bottom
    row's depth, about 2.4 m, is below the image anyway).
    """
    start = s_cam + 1.0
    near = a < start + _NEAR_SPLIT_M
    a_far, b_far = a[~near], b[~near]
    a_n, b_n = np.maximum(a[near], start), b[near]
    keep = a_n < b_n
    a_n, b_n = a_n[keep], b_n[keep]
    counts = np.ceil(b_n - a_n).astype(int)
    if counts.size == 0:
        return a_far, b_far
    first = np.repeat(a_n, counts)
    offset = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    lo = first + offset
    hi = np.minimum(lo + 1.0, np.repeat(b_n, counts))
    return np.concatenate([lo, a_far]), np.concatenate([hi, b_far])


def _hash(n: np.ndarray, k: int) -> np.ndarray:
    """A fixed pseudo-random number in [0, 1) per dash index and boundary (worn dashes)."""
    return ((n * 2654435761 + k * 40503) % 1000003) / 1000003.0


class SceneCameras:
    """The three camera images of the scenes of one run: a :class:`Renderer` with the run's
    scenery, made again when the road changes, and the run's sensor noise.

    Parameters
    ----------
    rig : CameraRig
    scene_class, condition : str
        The scenery (:func:`~hybrid_drive.sim.scenery.make_scenery`) and the condition.
    noise_sigma : float
        Sensor noise [grey levels].
    """

    def __init__(self, rig: CameraRig, scene_class: str, condition: str,
                 noise_sigma: float) -> None:
        self.rig, self.scene_class, self.condition = rig, scene_class, condition
        self.noise_sigma = noise_sigma
        self.reset(0)

    def reset(self, seed: int | None = None) -> None:
        """Seed the scenery and the sensor noise of the next run."""
        self._seed = 0 if seed is None else int(seed)
        self._rng = np.random.default_rng(self._seed)
        self._renderer = None
        self._road = None

    def render(self, scene: Scene) -> np.ndarray:
        """The three camera images of ``scene`` (3, H, W, 3) BGR uint8."""
        if self._renderer is None or self._road is not scene.road:
            scenery = make_scenery(scene.road, self.scene_class, self.condition,
                                   np.random.default_rng(self._seed), traffic=False)
            self._renderer = Renderer(self.rig, scenery, self.noise_sigma)
            self._road = scene.road
        return self._renderer.render(scene, self._rng)
