"""
Does a decimated robot lower the render floor while keeping the picture the ranker sees? Meta-World's Sawyer
meshes (nearly all of a frame's 66k triangles) simplified to a share of their faces (fast-simplification,
quadric decimation), the scene otherwise as `record-demos` and `train` render it (84x84 corner2; shadows,
multisampling and reflections off): the render's milliseconds, the frames' change, and the VOC of a ranker
fitted on today's frames, on scripted-expert episodes rendered both ways.

    pip install fast-simplification   # this study's only extra; not a dependency of the package
    python studies/render_decimated/render_decimated.py --ranker ~/sb3-r2r-runs/rankers/hammer-v3-bce \
        --out studies/render_decimated/result.json
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")

from sb3_rank2reward.envs.metaworld import make_metaworld_env, needs_flip
from sb3_rank2reward.experts.metaworld import expert_policy
from sb3_rank2reward.metrics import value_order_correlation
from sb3_rank2reward.ranker import Ranker
from sb3_rank2reward.reward_input import CameraFrames

STL_RECORD = np.dtype([("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])


def read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A binary STL's unique vertices ``(V, 3)`` and triangles ``(F, 3)`` (indices into them)."""
    data = path.read_bytes()
    count = int(np.frombuffer(data, "<u4", 1, 80)[0])
    records = np.frombuffer(data, STL_RECORD, count, 84)
    corners = records["vertices"].reshape(-1, 3).astype(np.float64)
    vertices, index = np.unique(corners, axis=0, return_inverse=True)
    return vertices, index.reshape(-1, 3)


def write_stl(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    corners = vertices[faces].astype(np.float32)
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    records = np.zeros(len(faces), STL_RECORD)
    records["normal"], records["vertices"] = normals, corners
    path.write_bytes(b"\0" * 80 + np.uint32(len(faces)).tobytes() + records.tobytes())


def decimated_assets(assets: Path, keep: float, out: Path, whole: frozenset[str] = frozenset()) -> dict[str, int]:
    """A copy of Meta-World's assets whose robot meshes, but those named in ``whole``, keep ``keep`` of their
    faces; faces per mesh after."""
    simplify = importlib.import_module("fast_simplification").simplify
    shutil.copytree(assets, out)
    faces_after = {}
    for stl in sorted((out / "objects" / "meshes" / "xyz_base").glob("*.stl")):
        vertices, faces = read_stl(stl)
        if keep < 1 and stl.stem not in whole:
            vertices, faces = simplify(vertices, faces, target_reduction=1 - keep)
        write_stl(stl, vertices, faces)
        faces_after[stl.stem] = len(faces)
    return faces_after


class Camera:
    """Frames of one model from the task's camera, oriented and preprocessed as `make_metaworld_env`'s."""

    def __init__(self, xml: Path, camera: str, size: int) -> None:
        import mujoco

        self.model = mujoco.MjModel.from_xml_path(str(xml))
        self.model.vis.quality.shadowsize = 0
        self.model.vis.quality.offsamples = 0
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, size, size)
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.camera, self.flip = camera, needs_flip(camera)

    def frame(self, qpos: np.ndarray, mocap_pos: np.ndarray, mocap_quat: np.ndarray, body_pos: np.ndarray,
              body_quat: np.ndarray, site_pos: np.ndarray) -> np.ndarray:
        """The frame of one physics state (the model's body and site positions too: Meta-World moves some)."""
        import mujoco

        self.data.qpos[:], self.data.mocap_pos[:], self.data.mocap_quat[:] = qpos, mocap_pos, mocap_quat
        self.model.body_pos[:], self.model.body_quat[:], self.model.site_pos[:] = body_pos, body_quat, site_pos
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, self.camera)
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        pixels = self.renderer.render()
        return np.ascontiguousarray(pixels[::-1, ::-1]) if self.flip else pixels


def expert_states(task: str, episodes: int, camera: str,
                  size: int) -> tuple[list[list[tuple]], list[np.ndarray], Path]:
    """Each scripted-expert episode's physics states (up to 10 steps after its first success), its frames from
    `make_metaworld_env` itself, and the task's model file."""
    env = make_metaworld_env(task, seed=0, camera=camera, size=size, max_episode_steps=150)
    policy = expert_policy(task)
    raw: Any = env.unwrapped
    states, frames = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=episode)
        run, shown, after = [], [], None
        for _ in range(150):
            run.append((raw.data.qpos.copy(), raw.data.mocap_pos.copy(), raw.data.mocap_quat.copy(),
                        raw.model.body_pos.copy(), raw.model.body_quat.copy(), raw.model.site_pos.copy()))
            shown.append(np.asarray(env.render()))
            obs, _, terminated, truncated, info = env.step(policy.get_action(obs))
            if after is None and info.get("success"):
                after = 0
            if after is not None:
                after += 1
            if terminated or truncated or (after is not None and after > 10):
                break
        states.append(run)
        frames.append(np.stack(shown))
    xml = Path(raw.model_name)
    env.close()
    return states, frames, xml


def render_ms(camera: Camera, states: list[tuple], repeats: int) -> float:
    """Median over ``repeats`` of the mean milliseconds a frame, over the states given."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for state in states:
            camera.frame(*state)
        times.append((time.perf_counter() - start) / len(states) * 1000)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--task", default="hammer-v3")
    parser.add_argument("--ranker", type=Path, required=True, help="a ranker fitted on the task's corner2 videos")
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--keep", type=float, nargs="+", default=[1.0, 0.5, 0.25, 0.1])
    parser.add_argument("--whole", nargs="*", default=[],
                        help="meshes left whole (eGripperBase and l6: the robot's two colliding meshes)")
    parser.add_argument("--out", type=Path, default=Path("studies/render_decimated/result.json"))
    args = parser.parse_args()
    import metaworld

    camera_name, size = "corner2", 84
    states, shown, env_xml = expert_states(args.task, args.episodes, camera_name, size)
    assets = Path(metaworld.__file__).parent / "assets"
    ranker = Ranker.load(args.ranker)
    reward_input = CameraFrames.for_model(ranker)

    def voc(frames: list[np.ndarray]) -> list[float]:
        return [value_order_correlation(ranker.score(np.stack([reward_input.from_frame(f) for f in episode]))
                                        .numpy()) for episode in frames]

    result: dict[str, Any] = {"task": args.task, "camera": camera_name, "size": size, "episodes": args.episodes,
                              "whole": args.whole, "frames": int(sum(len(s) for s in states)),
                              "load_average_at_start": os.getloadavg(),
                              "voc_of_make_metaworld_env_frames": voc(shown), "keep": {}}
    timed = [s for episode in states for s in episode]
    with tempfile.TemporaryDirectory() as tmp:
        cameras = {}
        for keep in args.keep:
            copy = Path(tmp) / f"keep{keep}"
            faces = decimated_assets(assets, keep, copy, frozenset(args.whole))
            cameras[keep] = camera = Camera(copy / env_xml.relative_to(assets), camera_name, size)
            frames = [np.stack([camera.frame(*s) for s in episode]) for episode in states]
            change = [float(np.abs(f.astype(np.int16) - g).mean()) for f, g in zip(frames, shown, strict=True)]
            result["keep"][str(keep)] = {"robot_faces": sum(faces.values()), "faces_per_mesh": faces,
                                         "mean_abs_pixel_change_of_255": float(np.mean(change)),
                                         "voc": voc(frames)}
        for _ in range(2):  # the settings alternated, so a loaded machine's drift falls on all of them
            for keep, camera in cameras.items():
                result["keep"][str(keep)].setdefault("render_ms", []).append(render_ms(camera, timed, 3))
        for camera in cameras.values():
            camera.renderer.close()  # before the interpreter's exit unloads EGL
    result["load_average_at_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
