"""`python -m tests.e2e.tiny_run TASK ARGS...`: `experiments.run` itself (the same CLI, stages,
workdir, lock, log and exit codes) on its quick config shrunk further, so that a crash test can
afford several whole runs on 2 CPU cores: 2 IAAformer epochs (TrajGAN as quick: 1200 steps,
enough for plans that pass the safety checks), 8 candidates and 2 executions per iteration
(2 iterations), 1 trial unless --trials says otherwise."""

import dataclasses
import sys

from experiments import configs, run

TINY = dict(align_steps=50, cem_population=8, cem_executions=2, cem_elites=2, trials=1)


def tiny_config(task: str, quick: bool = False):
    return dataclasses.replace(configs.get_config(task, True), **TINY)


if __name__ == "__main__":
    run.get_config = tiny_config
    sys.exit(run.main(sys.argv[1:]))
