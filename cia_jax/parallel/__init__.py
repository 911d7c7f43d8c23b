"""Multi-device scale-out with JAX's own distribution (issue #9).

- `mesh`: one-axis device meshes, shardings, `initialize_distributed` for several hosts;
- `tscem`: a TS-CEM iteration with the candidates sharded and only the elites gathered, and
  the real evaluation (TrajGAN -> MJX rollout -> IAAformer reward);
- `data_parallel`: data-parallel IAAformer and TrajGAN training steps;
- `checkpoint`: orbax save / restore of sharded pytrees with their shardings.
"""
