"""Learn a skill from human demonstrations and adapt it to novel scenes: `python -m experiments.run TASK`.

Stages (Algorithm 1): preprocessing (priors: generated synthetic demonstrations, or a folder of
priors files given with --data, every file validated before any work starts), learning
(IAAformer, TrajGAN, semantic directions; reused from checkpoints in the workdir), adaptation
(GAN inversion to the scene's object, TS-CEM in MJX, elite executions on the robot adapter).
`main` parses the flags into a `RunConfig` (`experiments.configs`); `run(config, workdir)` works.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

# Offscreen rendering of the execution videos needs a headless OpenGL before mujoco is
# imported: EGL (Mesa's llvmpipe on a CPU-only machine); MUJOCO_GL=osmesa works too.
os.environ.setdefault("MUJOCO_GL", "egl")

from cia_jax import fault  # noqa: E402
from experiments import configs  # noqa: E402
from experiments.workdir import WorkdirError, lock, open_run  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    args = configs.parser(description=__doc__.splitlines()[0]).parse_args(argv)
    workdir = args.workdir or Path("runs") / args.task
    try:  # a held workdir is refused before anything slow (the task registry imports JAX)
        if workdir.exists():
            lock(workdir)
    except WorkdirError as e:
        return _error(e)
    try:
        config, stages = configs.from_flags(args), configs.parse_stages(args.stages)
        videos = configs.parse_videos(args)
    except configs.ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return run(config, workdir, stages, data=args.data, force_new=args.force_new, video=videos)


def run(
    config,
    workdir: Path,
    stages=configs.STAGES,
    data: Path | None = None,
    force_new: bool = False,
    video: bool | int | None = configs.VIDEO_TRIALS,
) -> int:
    """The stages of `config` in `workdir`; the exit code (2 with one `error:` line on bad input,
    a held or foreign workdir, an unreachable arm or a full disk). `video`: how many trials'
    policy executions to render (None or True: all; 0 or False: none)."""
    say = lambda m: print(m, flush=True)  # noqa: E731
    stored = configs.to_dict(config)
    try:  # before the slow imports: a held or foreign workdir is refused at once; priors
        if workdir.exists():  # files are validated before a new workdir is created
            lock(workdir)
        if data is None:
            open_run(workdir, stored, force_new, say=say)
    except WorkdirError as e:
        return _error(e)
    from cia_jax.adapt.log import LogError
    from cia_jax.checkpoint import CheckpointError
    from cia_jax.hardware.base import ControllerUnavailable, SafetyError
    from cia_jax.priors.format import PriorsError
    from experiments import pipeline

    pipeline.enable_compilation_cache()
    t0 = time.time()
    try:
        priors, source = pipeline.load_or_generate_priors(config, data)
        if data is not None:
            open_run(workdir, stored, force_new, say=say)
    except (PriorsError, WorkdirError) as e:
        return _error(e)
    fault.point("priors")
    say(
        f"[priors] {config.task}: {source}; {pipeline.summarize(priors)} ({time.time() - t0:.1f} s)"
    )
    try:
        return pipeline.run(config, priors, workdir, set(stages), t_start=t0, video=video)
    except (WorkdirError, LogError, CheckpointError, SafetyError) as e:  # SafetyError: at connect
        return _error(e)
    except ControllerUnavailable as e:  # nothing was executed or recorded: the log is intact
        return _error(f"{e}; the log is intact: run the same command again once the arm is back")
    except OSError as e:  # a full disk while writing results or checkpoints
        return _error(
            f"{e.filename or workdir}: {e.strerror or e}; the last complete state is kept"
        )


def _error(e) -> int:
    print(f"error: {e}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
