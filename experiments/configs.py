"""Per-task configs (`get_config(task, quick)`), flax-examples style."""

from __future__ import annotations

import dataclasses

from cia_jax.tasks import TASKS, check_task


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything `python -m experiments.run TASK` does, in one frozen record (saved as JSON)."""

    task: str
    seed: int = 0
    n_videos: int = 96  # synthetic human demonstrations generated when --data is not given
    # Contrast (IAAformer)
    # 600 steps: the reward ranks executions by success (within-trial ROC AUC 0.77 default
    # model, 0.93 quick model; 60 steps: 0.30, i.e. worse than chance; see README, "Adapt").
    align_steps: int = 600
    align_batch: int = 8
    # Imitate (TrajGAN)
    gan_steps: int = 3000
    traj_steps: int = 64
    directions: int = 6  # K semantic directions
    substeps: int = 20  # physics steps (4 ms) per trajectory step: 64 steps = 5.1 s
    # Adapt
    # candidates rolled out per iteration (CPU-sized; 1024 on a GPU)
    cem_population: int = 64
    cem_executions: int = 20  # elite candidates sent to the robot per iteration (paper: 20)
    cem_elites: int = 5
    cem_iterations: int = 2
    trials: int = 30
    reward_demos: int = 4  # human demonstrations the reward is averaged over
    # "two_sided": robot -> human and human -> robot nearest-neighbour distances averaged
    # (coverage of the demonstration's phases); "one_sided": the paper's Eq. reward.
    reward: str = "two_sided"
    # The real arm's recording camera, calibrated (`--camera FILE.json`): eye (3, metres,
    # anchor frame), world-to-camera rotation rows (9; x right, y down, z forward), fx, fy,
    # cx, cy (pixels), width, height (pixels). Empty: the scene's nominal recording camera.
    camera_calibration: tuple = ()
    quick: bool = False


def get_config(task: str, quick: bool = False) -> RunConfig:
    """The default config of `task`; `quick=True` shrinks every stage to run in minutes."""
    check_task(task)
    cfg = RunConfig(task=task)
    if quick:
        cfg = dataclasses.replace(
            cfg, n_videos=32, align_steps=300, gan_steps=1200, cem_population=32, cem_executions=6,
            cem_elites=3, trials=4, reward_demos=4, quick=True,
        )  # fmt: skip
    return cfg


__all__ = ["RunConfig", "get_config", "TASKS"]
