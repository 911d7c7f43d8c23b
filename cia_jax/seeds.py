"""Every random stream of a run, named in one place, each derived from the run's one root seed.

`stream_key(root_seed, stream, *indices)` is `fold_in(PRNGKey(root_seed), STREAMS[stream])`
with `indices` (a trial, a reward source) folded in one after another; `stream_seed` is the
same stream as a 31-bit integer for the library calls that take an integer seed (the synthetic
demonstrations, the IAAformer's training config, the simulated robot). Nothing else in the tree
builds a key from the config's seed, so two streams never share draws by an accident of
arithmetic (as `PRNGKey(seed + 1)` and a neighbouring run's `PRNGKey(seed' + 0)` did).

A stream's id is fixed once given: adding a stream (a new id) leaves every other stream's draws
as they were, so existing results stay reproducible. Never reuse or renumber an id.
"""

from __future__ import annotations

import jax

# name -> stream id (folded into the root key; fixed forever once given).
STREAMS = {
    "data": 0,  # the synthetic human demonstrations (`priors.synthetic.generate_videos`)
    "align": 1,  # the IAAformer's initialisation and batches (`align.train.TrainConfig.seed`)
    "robot": 2,  # the simulated robot's per-scene perturbations (`hardware.sim_robot.SimRobot`)
    "trajgan": 3,  # TrajGAN initialisation and training draws
    "trajgan_curves": 4,  # the fixed samples of the TrajGAN curves (`experiments.curves`)
    "adapt": 5,  # TS-CEM and GAN inversion of every trial (`adapt.host.TrialRunner.run_trial`)
    "cls": 6,  # the CLS baseline classifier
    "bc": 7,  # the BC baseline
    "frame_rewards": 8,  # the demonstrations the CQL baselines' frame rewards average over
    "cql": 9,  # the CQL baselines, one per reward source (index: the source)
    "novel_layouts": 10,  # evaluation scenes (index: the trial)
    "offline_layouts": 11,  # scenes of the baselines' offline data set
}


def _check(stream: str) -> None:
    if stream not in STREAMS:
        raise KeyError(f"seeds: unknown stream '{stream}'; valid: {', '.join(STREAMS)}")


def stream_key(root_seed: int, stream: str, *indices: int) -> jax.Array:
    """The key of `stream` under the run's `root_seed`, with `indices` folded in in turn."""
    _check(stream)
    key = jax.random.fold_in(jax.random.PRNGKey(int(root_seed)), STREAMS[stream])
    for i in indices:
        key = jax.random.fold_in(key, int(i))
    return key


def stream_seed(root_seed: int, stream: str) -> int:
    """`stream` as a non-negative 31-bit integer seed, for library calls that take one."""
    return int(jax.random.randint(stream_key(root_seed, stream), (), 0, 2**31 - 1))


__all__ = ["STREAMS", "stream_key", "stream_seed"]
