"""How expert videos were recorded (environment, camera, frame size, task variation, noise), kept with them."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from sb3_rank2reward.serialization import write_file_atomically

RECORDING_FILE = "recording.json"
HORIZON_FOLDER = "horizon"  # record-demos' OUT/horizon/SPLIT: the episodes of OUT/SPLIT, run on to the RL horizon


@dataclass(frozen=True)
class Recording:
    """
    Where expert videos come from, so that the reward's live camera frames during RL are made the same way.

    ``sb3-r2r record-demos`` writes it next to the videos, ``fit-ranker`` copies it into the ranker directory and
    ``sb3-r2r train`` renders with its camera and frame size (then applies the ranker's own preprocessing).

    :param env: the environment (a Meta-World task or a gymnasium id)
    :param camera: the camera name (Meta-World), if any
    :param frame_size: the width and height of the recorded frames, if fixed
    :param fixed_variation: Meta-World: the seed of the one task variation (goal and object positions) every
        episode started from; ``None``: positions drawn afresh at every reset
    :param expert_action_noise: the standard deviation of the noise added to the scripted expert's actions
        (record-demos' ``--action-noise``), kept as a record; ``None``: none, or not recorded by record-demos
    :param horizon: the steps the episodes of ``horizon/`` beside the videos run (record-demos' ``--horizon``):
        the same episodes, run on after the videos' end, as the discriminator's expert; ``None``: none recorded
    :param expert_aim: Meta-World reach tasks: ``"fingertips"`` where the scripted expert aimed its fingertips at
        the goal (record-demos' ``--expert-aim``; ``train`` makes goal images with the same expert); ``None``:
        Meta-World's own expert, which aims its wrist
    :param camera_jitter: the ranges the viewpoints were drawn from (record-demos' ``--camera-jitter``; see
        :class:`~sb3_rank2reward.envs.camera.CameraJitter`), or the fixed offset (``--camera-offset``, under
        ``"fixed_offset"``); ``None``: every video from ``camera`` itself
    :param views: how many viewpoints filmed each episode at once (record-demos' ``--views``; each view's video
        is ``NAME_IIII.viewV.mp4``); ``None``: one
    :param camera_poses: the viewpoint of each video, by file name (``NAME_IIII.mp4``), as
        :meth:`~sb3_rank2reward.envs.camera.CameraPose.to_json` gives it; ``None``: all from ``camera`` itself
    """

    env: str
    camera: str | None = None
    frame_size: int | None = None
    fixed_variation: int | None = None
    expert_action_noise: float | None = None
    horizon: int | None = None
    expert_aim: str | None = None
    camera_jitter: dict[str, Any] | None = None
    views: int | None = None
    camera_poses: dict[str, dict[str, Any]] | None = None

    def cameras(self) -> set[str]:
        """The named cameras the videos were filmed from, moved or not (none for a recording without camera)."""
        named = {str(pose["camera"]) for pose in (self.camera_poses or {}).values()}
        return named or ({self.camera} if self.camera else set())

    def unseen_camera(self, camera: str | None, videos: str = "the ranker's videos",
                      consequence: str = "its reward may not transfer") -> str | None:
        """
        Why a reward rendered from ``camera`` may not transfer: it is not one the videos were filmed from (a
        sentence); ``None`` where it is, or where either is unknown.

        :param camera: the reward's camera during RL
        :param videos: what the videos are, as the sentence names them
        :param consequence: what follows for the reward, as the sentence says it
        """
        cameras = self.cameras()
        if camera is None or not cameras or camera in cameras:
            return None
        moved = ", moved per episode" if self.camera_jitter else ""
        return (f"the reward's camera {camera} is not one {videos} were recorded from "
                f"({', '.join(sorted(cameras))}{moved}): {consequence} (docs/video.md, \"Cameras and viewpoints\")")

    def viewpoint(self, video: str | Path) -> str | None:
        """
        The viewpoint label of one of the videos (``None``: the recording has no poses, or not this video's).

        :param video: the video's path or file name
        """
        pose = (self.camera_poses or {}).get(Path(video).name)
        return None if pose is None else str(pose.get("label", pose["camera"]))

    def to_json(self) -> dict:
        """The fields as a JSON-serialisable dict."""
        return asdict(self)

    def save(self, folder: str | Path) -> Path:
        """Write ``recording.json`` into ``folder``."""
        path = Path(folder) / RECORDING_FILE
        path.parent.mkdir(parents=True, exist_ok=True)
        return write_file_atomically(path, json.dumps(self.to_json(), indent=2))

    @classmethod
    def load(cls, folder: str | Path) -> Recording | None:
        """
        Read ``folder/recording.json``; ``None`` if there is none.

        :param folder: a video folder or a ranker directory
        """
        path = Path(folder) / RECORDING_FILE
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text())
            # every field but env is optional: files written before a field existed lack it
            return cls(env=str(data["env"]), **{f.name: data.get(f.name) for f in fields(cls) if f.name != "env"})
        except (json.JSONDecodeError, KeyError, TypeError) as error:
            raise ValueError(f"{path}: not a valid recording description ({error})") from error

    @classmethod
    def find(cls, path: str | Path, levels: int = 2) -> Recording | None:
        """
        The recording of the videos under ``path``: its own ``recording.json`` or that of a parent folder.

        :param path: a video folder (e.g. ``OUT/train`` of ``record-demos``)
        :param levels: how many parent folders to look in
        """
        folder = Path(path).resolve()
        for candidate in [folder, *folder.parents][: levels + 1]:
            recording = cls.load(candidate)
            if recording is not None:
                return recording
        return None
