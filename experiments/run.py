"""Learn a skill from human demonstrations and adapt it to novel scenes: `python -m experiments.run TASK`.

Stages (Algorithm 1): preprocessing (priors: generated synthetic demonstrations, or a folder of
priors files given with --data, every file validated before any work starts), learning
(IAAformer, TrajGAN, semantic directions; reused from checkpoints in the workdir), adaptation
(GAN inversion to the scene's object, TS-CEM in MJX, elite executions on the robot adapter).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

# Offscreen rendering of the execution videos needs a headless OpenGL before mujoco is
# imported: EGL (Mesa's llvmpipe on a CPU-only machine); MUJOCO_GL=osmesa works too.
os.environ.setdefault("MUJOCO_GL", "egl")

from cia_jax import fault  # noqa: E402
from cia_jax.tasks import TASKS  # noqa: E402
from experiments.configs import get_config  # noqa: E402
from experiments.workdir import WorkdirError, lock, open_run  # noqa: E402


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.run", description=__doc__.splitlines()[0]
    )
    ap.add_argument("task", help=f"task to learn, one of: {', '.join(TASKS)}")
    ap.add_argument(
        "--workdir",
        type=Path,
        default=None,
        help="where checkpoints, logs and results go (default runs/TASK)",
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    ap.add_argument(
        "--quick", action="store_true", help="a tiny config that runs end to end in minutes"
    )
    ap.add_argument(
        "--data",
        type=Path,
        default=None,
        help="folder of priors .npz files to use instead of generated demonstrations",
    )
    ap.add_argument("--hardware", choices=("sim", "realman", "dry-run"), default="sim",
                    help="robot adapter for the elite executions (default: simulated robot)")  # fmt: skip
    ap.add_argument(
        "--robot-ip",
        default="192.168.1.18",
        help="Realman controller address (--hardware realman/dry-run)",
    )
    ap.add_argument("--robot-port", type=int, default=8080, help="Realman controller port")
    ap.add_argument("--camera", type=Path, default=None,
                    help="JSON calibration of the real arm's recording camera: eye [3] (m, robot origin frame), "
                         "world_to_cam [3][3] (rows x right, y down, z forward), fx, fy, cx, cy, width, height (px)")  # fmt: skip
    ap.add_argument("--reward", choices=("two_sided", "one_sided"), default=None,
                    help="alignment reward: two_sided (default; robot->human and human->robot) or "
                         "one_sided (the paper's Eq. reward)")  # fmt: skip
    ap.add_argument(
        "--trials", type=int, default=None, help="evaluation trials (default: the config's, 30)"
    )
    ap.add_argument("--population", type=int, default=None,
                    help="TS-CEM candidates rolled out in MJX per iteration (default 64; use 1024 on a GPU)")  # fmt: skip
    ap.add_argument("--rollouts", choices=("auto", "mjx", "c"), default="auto",
                    help="where TS-CEM rolls its candidates out: batched MJX, or MuJoCo C one by one "
                         "(auto: MJX on a GPU, MuJoCo C on a CPU, where it is ~20x faster)")  # fmt: skip
    ap.add_argument("--force-new", action="store_true",
                    help="the workdir holds a run of another config: move it aside (WORKDIR.old-TIMESTAMP) "
                         "and start afresh (without it such a workdir is refused)")  # fmt: skip
    ap.add_argument("--no-video", action="store_true",
                    help="skip the execution videos (WORKDIR/videos/*.mp4; the report still is written)")  # fmt: skip
    ap.add_argument(
        "--stages",
        default="all",
        help="comma list of stages to run: priors,learn,adapt (default all)",
    )
    return ap


def load_or_generate_priors(cfg, data: Path | None) -> tuple[list, str]:
    """The task's human priors: every file of `data` validated first, else generated."""
    from cia_jax.priors.format import PriorsError, load_folder

    if data is not None:
        priors, metas, paths = load_folder(data)
        tasks = {m.get("task") for m in metas if "task" in m}
        if tasks and tasks != {cfg.task}:
            raise PriorsError(
                f"{data}: key 'task': files are for {sorted(tasks)}, not '{cfg.task}'"
            )
        return priors, f"{len(paths)} files from {data}"
    from cia_jax.priors.synthetic import generate_videos

    return generate_videos(
        cfg.task, cfg.n_videos, cfg.seed
    ), f"{cfg.n_videos} synthetic demonstrations (seed {cfg.seed})"


def summarize(priors: list) -> str:
    import numpy as np

    lengths = np.array([p.length for p in priors])
    contact = np.array([float(np.asarray(p.contact).mean()) for p in priors])
    reach = np.array([float(np.linalg.norm(np.asarray(p.wrist_pos), axis=1).max()) for p in priors])
    return (
        f"videos {len(priors)}, frames {lengths.min()}-{lengths.max()} (mean {lengths.mean():.0f}), "
        f"contact fraction {contact.mean():.2f}, max wrist distance from anchor {reach.max():.2f} m"
    )


def enable_compilation_cache() -> None:
    """Persistent XLA cache: MJX and the generators compile slowly on a laptop CPU; a second
    run of the same config compiles nothing (override the folder with JAX_COMPILATION_CACHE_DIR)."""
    import os

    import jax

    path = os.environ.get("JAX_COMPILATION_CACHE_DIR", os.path.expanduser("~/.cache/cia_jax/xla"))
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.task not in TASKS:
        print(
            f"error: unknown task '{args.task}'; valid tasks: {', '.join(TASKS)}", file=sys.stderr
        )
        return 2
    cfg = get_config(args.task, args.quick)
    cfg = dataclasses.replace(cfg, seed=args.seed)
    if args.trials is not None:
        if args.trials < 1:
            print(f"error: --trials must be >= 1, got {args.trials}", file=sys.stderr)
            return 2
        cfg = dataclasses.replace(cfg, trials=args.trials)
    if args.population is not None:
        if args.population < cfg.cem_executions:
            print(f"error: --population must be >= {cfg.cem_executions} (the executions per iteration), "
                  f"got {args.population}", file=sys.stderr)  # fmt: skip
            return 2
        cfg = dataclasses.replace(cfg, cem_population=args.population)
    if args.reward is not None:
        cfg = dataclasses.replace(cfg, reward=args.reward)
    if args.camera is not None:
        try:
            c = json.loads(args.camera.read_text())
            rot = [x for row in c["world_to_cam"] for x in row]
            if len(c["eye"]) != 3 or len(rot) != 9:
                raise ValueError("eye must have 3 numbers and world_to_cam 3 x 3")
            flat = (*c["eye"], *rot, *(c[k] for k in ("fx", "fy", "cx", "cy", "width", "height")))
            cfg = dataclasses.replace(cfg, camera_calibration=tuple(float(x) for x in flat))
        except (OSError, ValueError, KeyError, TypeError) as e:
            print(f"error: --camera {args.camera}: {type(e).__name__}: {e}", file=sys.stderr)
            return 2
    stages = (
        {s.strip() for s in args.stages.split(",")}
        if args.stages != "all"
        else {"priors", "learn", "adapt"}
    )
    bad = stages - {"priors", "learn", "adapt"}
    if bad:
        print(
            f"error: --stages: unknown stage(s) {sorted(bad)}; valid: priors, learn, adapt",
            file=sys.stderr,
        )
        return 2
    workdir = args.workdir or Path("runs") / args.task
    say = lambda m: print(m, flush=True)  # noqa: E731
    try:
        # Before the slow imports: a workdir another run holds, or one of another config, is
        # refused at once. Priors files are validated before a new workdir is created.
        if workdir.exists():
            lock(workdir)
        if args.data is None:
            open_run(workdir, dataclasses.asdict(cfg), args.force_new, say=say)
    except WorkdirError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from cia_jax.priors.format import PriorsError

    enable_compilation_cache()
    t0 = time.time()
    try:
        if args.data is not None:
            priors, source = load_or_generate_priors(cfg, args.data)
            open_run(workdir, dataclasses.asdict(cfg), args.force_new, say=say)
        else:
            priors, source = load_or_generate_priors(cfg, None)
    except (PriorsError, WorkdirError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    fault.point("priors")
    print(
        f"[priors] {args.task}: {source}; {summarize(priors)} ({time.time() - t0:.1f} s)",
        flush=True,
    )
    from cia_jax.adapt.log import LogError
    from cia_jax.checkpoint import CheckpointError
    from cia_jax.hardware.base import ControllerUnavailable, SafetyError
    from experiments import pipeline

    try:
        return pipeline.run(cfg, priors, workdir, stages, args, t_start=t0)
    except (WorkdirError, LogError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except ControllerUnavailable as e:  # nothing was executed or recorded: the log is intact
        print(f"error: {e}; the log is intact: run the same command again once the arm is back",
              file=sys.stderr)  # fmt: skip
        return 2
    except SafetyError as e:  # at connect: the controller's frames or run mode refused
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a full disk while writing results or checkpoints
        print(f"error: {e.filename or workdir}: {e.strerror or e}; the last complete state is kept",
              file=sys.stderr)  # fmt: skip
        return 2


if __name__ == "__main__":
    sys.exit(main())
