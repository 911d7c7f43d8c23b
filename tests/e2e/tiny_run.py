"""`python -m tests.e2e.tiny_run TASK ARGS...`: `experiments.run` itself (the same CLI, stages,
workdir, lock, log and exit codes) on its quick config shrunk further, so that a crash test can
afford several whole runs on 2 CPU cores: 2 IAAformer epochs (TrajGAN as quick: 1200 steps,
enough for plans that pass the safety checks), 8 candidates and 2 executions per iteration
(2 iterations), 1 trial unless --trials says otherwise."""

import sys

from experiments import configs, run

TINY = {
    "align.train_steps": 50,
    "adapt.population": 8,
    "adapt.executions": 2,
    "adapt.elites": 2,
    "trials": 1,
}
_get_config = configs.get_config


def tiny_config(task: str, quick: bool = False):
    return configs.replace(_get_config(task, True), **TINY)


if __name__ == "__main__":
    configs.get_config = tiny_config
    sys.exit(run.main(sys.argv[1:]))
