"""Offscreen renders of the task scenes (MuJoCo's `Renderer`; set `MUJOCO_GL=egl` headless).

    MUJOCO_GL=egl python -m cia_jax.sim.render        # writes docs/img/scene_<task>.png

Each image shows one sampled layout after the scripted reference has run to its contact
phase, seen from the fixed scene camera (`scene_cam`, the camera the priors project through).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import jax
import mujoco
import numpy as np

from cia_jax.sim import reference, rollout, scenes
from cia_jax.tasks import TASKS


def render_scene(task: str, seed: int = 0, frame: float = 0.55, steps: int = 100) -> np.ndarray:
    """`[480, 640, 3]` uint8 image of `task` at fraction `frame` of its scripted reference."""
    lay = scenes.sample_layout(task, jax.random.PRNGKey(1000 + seed))
    traj = reference.reference_trajectory(task, lay, steps)
    mj = rollout.laid_out_mj_model(task, lay)
    renderer = mujoco.Renderer(mj, 480, 640)
    images = []
    at = int(frame * (steps - 1))

    def grab(t, d):
        if t == at:
            renderer.update_scene(d, camera="scene_cam")
            images.append(renderer.render().copy())

    rollout.rollout_c(task, lay, traj[: at + 1], 10, mj=mj, on_period=grab)
    renderer.close()
    return images[0]


def main(out_dir: str = "docs/img") -> None:
    """Writes one PNG per task to `out_dir`."""
    import matplotlib.pyplot as plt

    Path(out_dir).mkdir(parents=True, exist_ok=True)
    for task in TASKS:
        path = os.path.join(out_dir, f"scene_{task}.png")
        plt.imsave(path, render_scene(task))
        print(path)


if __name__ == "__main__":
    main(*sys.argv[1:])
