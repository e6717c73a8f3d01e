"""
What lowers the floor of a camera-reward step, the render: where a Meta-World frame's milliseconds go (scene
update, OpenGL render, pixel read-back), how they change with the frame size, the scene's optional passes and
the robot's meshes, against the frames `record-demos` and `train` render today (84x84 corner2; shadows,
multisampling and reflections already off).

    python studies/render_floor/render_floor.py --out studies/render_floor/result.json
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rank2reward.envs.metaworld import make_metaworld_env


def ms(fn: Callable[[], object], n: int) -> float:
    """The median over 3 repeats of ``fn``'s mean milliseconds over ``n`` calls."""
    times = []
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(n):
            fn()
        times.append((time.perf_counter() - start) / n * 1000)
    return float(np.median(times))


def parts(task: str, size: int, n: int) -> dict[str, Any]:
    """One env's render, part by part, with the passes and the robot's mesh group switched off one at a time."""
    import mujoco

    env = make_metaworld_env(task, seed=0, camera="corner2", size=size)
    env.reset(seed=0)

    def frame() -> np.ndarray:
        return np.asarray(env.render(), dtype=np.int16)

    reference = frame()
    raw: Any = env.unwrapped  # Meta-World's MuJoCo env: its model, data and renderer
    viewer = raw.mujoco_renderer._get_viewer("rgb_array")
    model, data = raw.model, raw.data
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
    camera.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "corner2")
    rgb = np.zeros((size, size, 3), np.uint8)

    def update() -> None:
        mujoco.mjv_updateScene(model, data, viewer.vopt, viewer.pert, camera, mujoco.mjtCatBit.mjCAT_ALL,
                               viewer.scn)

    def render() -> None:
        mujoco.mjr_render(viewer.viewport, viewer.scn, viewer.con)

    out: dict[str, Any] = {"env.render": ms(env.render, n), "update_scene": ms(update, n), "mjr_render": ms(render, n),
                           "read_pixels": ms(lambda: mujoco.mjr_readPixels(rgb, None, viewer.viewport, viewer.con), n)}
    if size != 84:
        env.close()
        return out
    changed = {}
    for name, flag in (("skybox", mujoco.mjtRndFlag.mjRND_SKYBOX), ("haze", mujoco.mjtRndFlag.mjRND_HAZE),
                       ("fog", mujoco.mjtRndFlag.mjRND_FOG)):
        viewer.scn.flags[flag] = 0
        out[f"env.render, {name} off"] = ms(env.render, n)
        changed[f"{name} off"] = float(np.abs(frame() - reference).mean())
        viewer.scn.flags[flag] = 1
    viewer.vopt.geomgroup[1] = 0  # Meta-World's group 1: the Sawyer's visual meshes, the table's and pedestal's
    out["env.render, mesh group 1 hidden"] = ms(env.render, n)
    changed["mesh group 1 hidden"] = float(np.abs(frame() - reference).mean())
    viewer.vopt.geomgroup[1] = 1
    meshes = [(int(model.mesh_facenum[model.geom_dataid[g]]),
               mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MESH, model.geom_dataid[g]), int(model.geom_group[g]))
              for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    out["mean_abs_pixel_change_of_255"] = changed
    out["drawn_mesh_faces"] = sum(f for f, _, group in meshes if group < 3)
    out["largest_meshes"] = [{"mesh": name, "faces": faces, "group": group} for faces, name, group in
                             sorted(meshes, reverse=True)[:6]]
    env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--task", default="reach-v3")
    parser.add_argument("--calls", type=int, default=200, help="calls per timing (3 repeats, median)")
    parser.add_argument("--out", type=Path, default=Path("studies/render_floor/result.json"))
    args = parser.parse_args()
    result: dict[str, Any] = {"task": args.task, "calls": args.calls, "load_average_at_start": os.getloadavg(),
                              "sizes": {}}
    for size in (84, 48, 64, 112, 84):  # 84 again last: the drift of a loaded machine over the run
        result["sizes"].setdefault(str(size), []).append(parts(args.task, size, args.calls))
        gc.collect()  # an old rendering env collected after a new one renders blanks the new one's frames
    result["load_average_at_end"] = os.getloadavg()
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
