"""Every random stream of a run, named in one place, each derived from the run's one root seed.

`stream_key(root_seed, stream, *indices)` is the key of a named stream (`STREAMS`), with
`indices` (a trial, a method, a layout) folded in one after another; `stream_seed` is the same
stream as a 31-bit integer for the library calls that take an integer seed (the synthetic
demonstrations, the IAAformer's training config, the simulated robot). Nothing else in the tree
builds a key from the config's seed, so two streams never share draws by an accident of
arithmetic.

This version keeps the historical arithmetic exactly, `PRNGKey(root_seed + offset)` with the
offsets below (and the trial folded into the novel-layout key), so the restructuring that
introduced the module changes no draw; the next commit replaces it with
`fold_in(PRNGKey(root_seed), STREAMS[stream])`.
"""

from __future__ import annotations

import jax

# name -> stream id (the offset the historical `PRNGKey(seed + offset)` used).
STREAMS = {
    "data": 0,  # the synthetic human demonstrations (`priors.synthetic.generate_videos`)
    "align": 0,  # the IAAformer's initialisation and batches (`align.train.TrainConfig.seed`)
    "robot": 0,  # the simulated robot's per-scene perturbations (`hardware.sim_robot.SimRobot`)
    "trajgan": 1,  # TrajGAN initialisation and training draws
    "trajgan_curves": 2,  # the fixed samples of the TrajGAN curves (`experiments.curves`)
    "adapt": 7,  # TS-CEM and GAN inversion of every trial (`adapt.host.TrialRunner.run_trial`)
    "cls": 11,  # the CLS baseline classifier
    "bc": 21,  # the BC baseline
    "frame_rewards": 31,  # the demonstrations the CQL baselines' frame rewards average over
    "cql": 41,  # the CQL baselines, one per reward source (index: the source)
    "novel_layouts": 1_000_003,  # evaluation scenes (index: the trial)
    "offline_layouts": 2_000_003,  # scenes of the baselines' offline data set
}
_ADDED = ("cql",)  # streams whose index was added to the offset, not folded in


def _check(stream: str) -> None:
    if stream not in STREAMS:
        raise KeyError(f"seeds: unknown stream '{stream}'; valid: {', '.join(STREAMS)}")


def stream_key(root_seed: int, stream: str, *indices: int) -> jax.Array:
    """The key of `stream` under the run's `root_seed`, with `indices` folded in in turn."""
    _check(stream)
    if stream in _ADDED:
        return jax.random.PRNGKey(int(root_seed) + STREAMS[stream] + sum(indices))
    key = jax.random.PRNGKey(int(root_seed) + STREAMS[stream])
    for i in indices:
        key = jax.random.fold_in(key, int(i))
    return key


def stream_seed(root_seed: int, stream: str) -> int:
    """`stream` as a non-negative integer seed, for library calls that take one."""
    _check(stream)
    return int(root_seed) + STREAMS[stream]


__all__ = ["STREAMS", "stream_key", "stream_seed"]
