"""Baselines and ablations of the paper's simulation tables (Table I, Table V).

- `policy`: state/action encoding and open-loop autoregressive rollout shared by BC and CQL.
- `bc`: behaviour cloning on the action priors (three fully connected layers).
- `cls`: the human-vs-robot video classifier of the CLS reward.
- `cql`: conservative Q-learning (CQL(H), twin critics, deterministic actor), pure init/update.
- `rewards`: the CLS / CASA / IAAformer reward sources (per frame and per trajectory).
- `offline`: the offline data set of robot rollouts and the trained CQL policies.
- `ablations`: Table V variants as options of `cia_jax.adapt.host.TrialRunner`.
"""
