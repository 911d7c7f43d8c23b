"""Ablations of the Inversion-Interaction method (Table V), as options of the one host loop.

- `no_inversion` (CIA-w/o-inversion): TS-CEM starts from a latent drawn from TrajGAN's prior
  `N(0, I)` instead of the inverted `v_init` ("randomly samples and generates trajectories from
  the latent space ... without initialization by GAN inversion"); no confidence gate, as there
  is no inversion. Row: the policy after the last iteration.
- `no_interactions` (CIA-w/o-interactions): the inverted trajectory alone, no TS-CEM; this is
  the `no_iteration` row of the full CIA run (the same execution, so it is not run twice).
- `no_iaaformer` (CIA-w/o-IAAformer): TS-CEM ranks candidates and executions by the CLS
  classifier's log-odds of "human", which ranks as `p(human)` does
  (`cia_jax.baselines.rewards.cls_source`), instead of the IAAformer alignment reward.
  Row: the policy after the last iteration.
- `cia`: the full method; row `iteration_{iterations}`.

Every variant is `cia_jax.adapt.host.TrialRunner` with `init_latent_fn` / `fitness_fn` set
(`make_runner`); nothing of the loop is copied.
"""

from __future__ import annotations

from collections.abc import Callable

import jax

from cia_jax.adapt.host import TrialRunner

VARIANTS = ("no_inversion", "no_interactions", "no_iaaformer", "cia")
LABELS = {
    "no_inversion": "CIA-w/o-inversion",
    "no_interactions": "CIA-w/o-interactions",
    "no_iaaformer": "CIA-w/o-IAAformer",
    "cia": "CIA",
}
RUNS = {
    "no_inversion": "no_inversion",
    "no_interactions": "cia",
    "no_iaaformer": "no_iaaformer",
    "cia": "cia",
}
"""The TrialRunner run each variant's row is read from (w/o-interactions shares CIA's run)."""


def random_latent(latent_dim: int = 8) -> Callable:
    """`fn(layout, key) -> [latent_dim]` draw from the prior `N(0, I)` (ignores the layout)."""
    return lambda layout, key: jax.random.normal(key, (latent_dim,))


def runner_options(run: str, cls_fitness: Callable | None = None, latent_dim: int = 8) -> dict:
    """`TrialRunner` keyword options of run "cia", "no_inversion" or "no_iaaformer"."""
    if run == "cia":
        return {}
    if run == "no_inversion":
        return {"init_latent_fn": random_latent(latent_dim)}
    if run == "no_iaaformer":
        if cls_fitness is None:
            raise ValueError("ablation no_iaaformer needs the classifier fitness (cls_fitness)")
        return {"fitness_fn": cls_fitness}
    raise ValueError(f"unknown ablation run '{run}'; valid: cia, no_inversion, no_iaaformer")


def make_runner(run: str, *args, cls_fitness: Callable | None = None, **kwargs) -> TrialRunner:
    """`TrialRunner(*args, **kwargs)` configured for ablation run `run` (see `runner_options`)."""
    learned = args[1] if len(args) > 1 else kwargs["learned"]
    latent_dim = int(learned.directions.shape[1])
    return TrialRunner(*args, **kwargs, **runner_options(run, cls_fitness, latent_dim))


def row_value(variant: str, row: dict, iterations: int) -> bool:
    """Success of `variant` in one trial row of its run (`RUNS[variant]`)."""
    if variant not in LABELS:
        raise ValueError(f"unknown ablation '{variant}'; valid: {', '.join(VARIANTS)}")
    key = "no_iteration" if variant == "no_interactions" else f"iteration_{iterations}"
    return bool(row.get(key, False))


__all__ = [
    "VARIANTS",
    "LABELS",
    "RUNS",
    "random_latent",
    "runner_options",
    "make_runner",
    "row_value",
]
