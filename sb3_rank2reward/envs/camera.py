"""Viewpoints of a Meta-World camera: a named camera's pose as azimuth, elevation, distance and look-at, and
per-episode random perturbations of it (``record-demos --camera-jitter``), applied by moving the named camera."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

TABLE_HEIGHT = 0.0
"""The height (m) of Meta-World's table top: a named camera's look-at is where its optical axis meets it."""
JITTER_KEYS = ("azimuth", "elevation", "distance", "lookat")

def _spec_pairs(spec: str, flag: str) -> Iterator[tuple[str, str, str]]:
    """
    The ``key=value`` pairs of a comma-separated viewpoint spec, each key checked against :data:`JITTER_KEYS`.

    :param spec: the option's value
    :param flag: the option, named in the error
    :return: ``(key, "=" or "", value)`` per pair
    """
    for part in filter(None, (p.strip() for p in spec.split(","))):
        key, sep, value = part.partition("=")
        if key not in JITTER_KEYS:
            raise ValueError(f"{flag}: unknown key {key!r} (known: {', '.join(JITTER_KEYS)})")
        yield key, sep, value



@dataclass(frozen=True)
class CameraPose:
    """
    Where a camera films from, as MuJoCo's free camera is described: it looks at ``lookat`` from ``distance``
    away, along the direction of ``azimuth`` and ``elevation``. The roll (about the optical axis) is the named
    camera's own, so a pose with no offset renders the named camera's picture.

    :param camera: the named camera the pose moves
    :param azimuth: degrees about the vertical axis (0: looking along +x, 90: along +y)
    :param elevation: degrees above the horizontal (negative: looking down)
    :param distance: metres from the camera to ``lookat``
    :param lookat: the point looked at, metres (x, y, z)
    :param offset: the offsets from the named camera's own pose this one was made with (``JITTER_KEYS``:
        degrees, degrees, a fraction of the distance, metres); empty for the named camera itself
    :param view: which of an episode's simultaneous views this is (``record-demos --views``)
    """

    camera: str
    azimuth: float
    elevation: float
    distance: float
    lookat: tuple[float, float, float]
    offset: dict[str, Any] = field(default_factory=dict)
    view: int = 0

    @property
    def label(self) -> str:
        """A short name of the viewpoint: the camera and its offsets (``corner2`` alone without any)."""
        if not any(np.any(np.asarray(v) != 0) for v in self.offset.values()):
            return self.camera
        o = self.offset
        look = ",".join(f"{v:+.2f}" for v in o.get("lookat", (0.0, 0.0)))
        return (f"{self.camera} az{o.get('azimuth', 0.0):+.1f} el{o.get('elevation', 0.0):+.1f} "
                f"d{o.get('distance', 0.0):+.2f} look({look})")

    def forward(self) -> np.ndarray:
        """The unit vector the camera looks along."""
        az, el = math.radians(self.azimuth), math.radians(self.elevation)
        return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])

    def position(self) -> np.ndarray:
        """The camera's position, metres."""
        return np.asarray(self.lookat) - self.distance * self.forward()

    def to_json(self) -> dict[str, Any]:
        """The pose as JSON data (``recording.json``'s ``camera_poses``)."""
        return {"camera": self.camera, "azimuth": self.azimuth, "elevation": self.elevation,
                "distance": self.distance, "lookat": list(self.lookat), "offset": dict(self.offset),
                "view": self.view, "label": self.label}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> CameraPose:
        """Rebuild a pose from :meth:`to_json`'s data."""
        look = [float(v) for v in data["lookat"]]
        return cls(camera=str(data["camera"]), azimuth=float(data["azimuth"]), elevation=float(data["elevation"]),
                   distance=float(data["distance"]), lookat=(look[0], look[1], look[2]),
                   offset=dict(data.get("offset", {})), view=int(data.get("view", 0)))


@dataclass(frozen=True)
class CameraJitter:
    """
    Random viewpoints around a named camera: each offset is drawn uniformly from ``[-range, range]``.

    Example:
        >>> CameraJitter.parse("azimuth=10,distance=0.1").azimuth
        10.0
        >>> CameraJitter.parse("roll=3")
        Traceback (most recent call last):
        ...
        ValueError: --camera-jitter: unknown key 'roll' (known: azimuth, elevation, distance, lookat)

    :param azimuth: the largest azimuth offset, degrees
    :param elevation: the largest elevation offset, degrees
    :param distance: the largest relative change of the distance to the look-at (0.2: 80% to 120%)
    :param lookat: the largest shift of the look-at point along x and along y (on the table), metres
    :param held_out_azimuth: a band ``(low, high)`` of azimuth offsets, degrees, kept for testing: training
        episodes never film from it, test episodes only from it; ``None``: none held out
    """

    azimuth: float = 30.0
    elevation: float = 20.0
    distance: float = 0.3
    lookat: float = 0.1
    held_out_azimuth: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for key in JITTER_KEYS:
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"--camera-jitter: {key} must be a finite number >= 0, not {value}")
        if self.azimuth > 180 or self.elevation > 60 or self.distance >= 1:
            raise ValueError(f"--camera-jitter: ranges must be azimuth <= 180 degrees, elevation <= 60 degrees and "
                             f"distance < 1 (relative), not {self.azimuth}, {self.elevation}, {self.distance}")
        if self.held_out_azimuth is not None:
            low, high = self.held_out_azimuth
            if not (-self.azimuth <= low < high <= self.azimuth) or high - low >= 2 * self.azimuth:
                raise ValueError(f"--held-out-azimuth {low} {high}: must be a band low < high inside the jitter's "
                                 f"azimuth range [-{self.azimuth}, {self.azimuth}], narrower than it")

    @classmethod
    def parse(cls, spec: str, held_out_azimuth: tuple[float, float] | None = None) -> CameraJitter:
        """
        Ranges from ``"azimuth=30,elevation=15,distance=0.2,lookat=0.1"`` (any subset; the rest keep their
        defaults; ``""``: all defaults).

        :param spec: comma-separated ``key=value`` pairs
        :param held_out_azimuth: see :class:`CameraJitter`
        """
        values: dict[str, float] = {}
        for key, sep, value in _spec_pairs(spec, "--camera-jitter"):
            try:
                values[key] = float(value) if sep else math.nan
            except ValueError:
                values[key] = math.nan
            if not math.isfinite(values[key]):
                raise ValueError(f"--camera-jitter: {key + sep + value!r} is not KEY=NUMBER")
        return cls(**values, held_out_azimuth=held_out_azimuth)

    def to_json(self) -> dict[str, Any]:
        """The ranges as JSON data (``recording.json``'s ``camera_jitter``)."""
        return {"azimuth": self.azimuth, "elevation": self.elevation, "distance": self.distance,
                "lookat": self.lookat,
                "held_out_azimuth": None if self.held_out_azimuth is None else list(self.held_out_azimuth)}

    def draw_offset(self, rng: np.random.Generator, test: bool) -> dict[str, Any]:
        """
        One random offset; with a held-out azimuth band, inside it for a test episode and outside it otherwise.

        :param rng: the generator
        :param test: the offset of a test episode
        """
        azimuth = rng.uniform(-self.azimuth, self.azimuth)
        if self.held_out_azimuth is not None:
            low, high = self.held_out_azimuth
            if test:
                azimuth = rng.uniform(low, high)
            else:  # uniform over the range with the band cut out
                azimuth = rng.uniform(-self.azimuth, self.azimuth - (high - low))
                azimuth += (high - low) * (azimuth >= low)
        look = rng.uniform(-self.lookat, self.lookat, 2)
        return {"azimuth": float(azimuth), "elevation": float(rng.uniform(-self.elevation, self.elevation)),
                "distance": float(rng.uniform(-self.distance, self.distance)),
                "lookat": [float(look[0]), float(look[1])]}


def offset_pose(base: CameraPose, offset: dict[str, Any], view: int = 0) -> CameraPose:
    """
    ``base`` moved by ``offset`` (keys of :data:`JITTER_KEYS`, each optional), elevation kept within
    [-89, 89] degrees.

    :param base: a named camera's own pose
    :param offset: degrees, degrees, relative distance, metres along x and y
    :param view: the view index the pose gets
    """
    look = list(offset.get("lookat", (0.0, 0.0)))
    return CameraPose(camera=base.camera, azimuth=base.azimuth + float(offset.get("azimuth", 0.0)),
                      elevation=float(np.clip(base.elevation + float(offset.get("elevation", 0.0)), -89, 89)),
                      distance=base.distance * (1 + float(offset.get("distance", 0.0))),
                      lookat=(base.lookat[0] + float(look[0]), base.lookat[1] + float(look[1]), base.lookat[2]),
                      offset={k: offset[k] for k in JITTER_KEYS if k in offset}, view=view)


def _camera_id(model: Any, camera: str) -> int:
    import mujoco

    index = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera))
    if index < 0:
        raise ValueError(f"no camera {camera!r} in this model")
    if model.cam_bodyid[index] != 0 or model.cam_mode[index] != mujoco.mjtCamLight.mjCAMLIGHT_FIXED:
        raise ValueError(f"camera {camera!r} moves with a body: only fixed world cameras (corner, corner2, ...) can "
                         "be given another viewpoint")
    return index


def named_camera_pose(model: Any, data: Any, camera: str) -> CameraPose:
    """
    A fixed world camera's own pose: its look-at is where its optical axis meets the table top.

    :param model: the ``mujoco.MjModel``
    :param data: its ``mujoco.MjData`` (after a forward pass: the camera's world position and axes)
    :param camera: the camera's name
    :raises ValueError: a camera on a body, one that does not look down at the table, or one straight above it
    """
    index = _camera_id(model, camera)
    rotation = np.asarray(model.cam_mat0[index]).reshape(3, 3)
    position = np.asarray(model.cam_pos0[index], dtype=np.float64)
    forward = -rotation[:, 2]
    if forward[2] >= -1e-3:
        raise ValueError(f"camera {camera!r} does not look down at the table: no look-at point to move it around")
    if forward[2] < -0.999:
        raise ValueError(f"camera {camera!r} looks straight down: its azimuth, about which it would turn, is undefined")
    distance = (TABLE_HEIGHT - position[2]) / forward[2]
    lookat = position + distance * forward
    return CameraPose(camera=camera, azimuth=math.degrees(math.atan2(forward[1], forward[0])),
                      elevation=math.degrees(math.asin(float(np.clip(forward[2], -1, 1)))), distance=float(distance),
                      lookat=(float(lookat[0]), float(lookat[1]), float(lookat[2])))


def _roll_free_axes(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera axes (columns x, y, z; the camera looks along -z) for ``forward`` with its y axis towards ``up``."""
    z = -forward / np.linalg.norm(forward)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def set_camera_pose(model: Any, data: Any, pose: CameraPose) -> None:
    """
    Move the named camera of ``pose`` there (``model.cam_pos`` and ``cam_quat``), keeping its roll, and update
    its world pose in ``data`` so that the next frame is rendered from it. Cameras do not act on the physics:
    the simulation goes on exactly as before.

    :param model: the ``mujoco.MjModel``
    :param data: its ``mujoco.MjData``
    :param pose: the pose, of one of the model's fixed world cameras
    """
    import mujoco

    index = _camera_id(model, pose.camera)
    original = np.asarray(model.cam_mat0[index]).reshape(3, 3)
    # the named camera's roll about its optical axis, measured from the roll-free axes of its own direction
    up = np.array([0.0, 0.0, 1.0 if original[2, 1] >= 0 else -1.0])  # corner cameras film upside down
    free = _roll_free_axes(-original[:, 2], up)
    roll = math.atan2(float(original[:, 0] @ free[:, 1]), float(original[:, 0] @ free[:, 0]))
    axes = _roll_free_axes(pose.forward(), up)
    x = math.cos(roll) * axes[:, 0] + math.sin(roll) * axes[:, 1]
    y = np.cross(axes[:, 2], x)
    rotation = np.stack([x, y, axes[:, 2]], axis=1)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rotation.reshape(-1))
    model.cam_pos[index] = pose.position()
    model.cam_quat[index] = quat
    mujoco.mj_camlight(model, data)  # the world pose the renderer reads; nothing else in data changes


class ViewSampler:
    """
    The viewpoints of each recorded episode: ``views`` poses per episode, each the named camera moved by a
    jitter offset (or a fixed offset), drawn from a generator of their own seeded by ``(seed, episode)``, so
    that the expert's episodes and noise are those of a recording without them.

    :param jitter: random offsets (``None``: none, only ``fixed_offset``)
    :param fixed_offset: every view of every episode from this offset (``record-demos --camera-offset``)
    :param views: simultaneous views of each episode (``record-demos --views``); more than one needs a jitter
    :param seed: the recording's seed
    :param n_train: episodes ``0 .. n_train - 1`` are training episodes, the rest test episodes (for a
        held-out azimuth band)
    """

    def __init__(self, jitter: CameraJitter | None = None, fixed_offset: dict[str, Any] | None = None,
                 views: int = 1, seed: int = 0, n_train: int = 0) -> None:
        if views < 1:
            raise ValueError(f"--views must be at least 1, not {views}")
        if views > 1 and jitter is None:
            raise ValueError("--views: more than one view needs --camera-jitter (the views would be the same)")
        if jitter is not None and fixed_offset is not None:
            raise ValueError("--camera-offset and --camera-jitter: choose one (a fixed viewpoint, or random ones)")
        self.jitter, self.fixed_offset, self.views = jitter, fixed_offset, views
        self.seed, self.n_train = seed, n_train

    def poses(self, episode: int, base: CameraPose) -> list[CameraPose]:
        """
        The poses episode ``episode`` is filmed from.

        :param episode: the index of the recorded episode (0-based, over train and test)
        :param base: the named camera's own pose
        """
        if self.jitter is None:
            return [offset_pose(base, self.fixed_offset or {}, 0)]
        rng = np.random.default_rng([self.seed, 2, episode])
        test = episode >= self.n_train
        return [offset_pose(base, self.jitter.draw_offset(rng, test), view) for view in range(self.views)]


def parse_offset(spec: str) -> dict[str, Any]:
    """
    A fixed offset from ``"azimuth=25,elevation=-5,distance=0.1,lookat=0.02:-0.03"`` (any subset).

    :param spec: comma-separated ``key=value`` pairs; ``lookat`` takes ``X:Y`` metres
    """
    offset: dict[str, Any] = {}
    for key, sep, value in _spec_pairs(spec, "--camera-offset"):
        try:
            numbers = [float(v) for v in value.split(":")]
        except ValueError:
            numbers = []
        wanted = 2 if key == "lookat" else 1
        if len(numbers) != wanted or not all(math.isfinite(v) for v in numbers):
            form = "X:Y" if wanted == 2 else "NUMBER"
            raise ValueError(f"--camera-offset: {key + sep + value!r} is not {key}={form}")
        offset[key] = numbers if key == "lookat" else numbers[0]
    if offset.get("distance", 0.0) <= -1:
        raise ValueError(f"--camera-offset: distance must be above -1 (relative), not {offset['distance']}")
    return offset
