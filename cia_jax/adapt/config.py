"""The adaptation phase's settings, one frozen record (no JAX import: the CLI builds it before
anything slow is loaded). `experiments.configs.RunConfig.adapt` is this record, so a setting has
the same name in the library, in the run's config and in its stored `config.json`."""

from __future__ import annotations

import dataclasses

# The alignment reward's distance (`adapt.reward.DISTANCES`; the run's default "outcome", since
# 2026-12-24: with the planner's hand turn, 2 iterations reach 0.8 or more on five of the six
# tasks against three with "two_sided", README "Adapt"): "two_sided", robot -> human and
# human -> robot nearest-neighbour distances averaged (coverage of every phase of the
# demonstration); "one_sided", the paper's Eq. reward; "outcome", both directions averaged over
# the last quarter of each video only, each end frame matched in the whole other video (the
# execution ends as the demonstration ends).
REWARDS = ("two_sided", "one_sided", "outcome")


@dataclasses.dataclass(frozen=True)
class AdaptConfig:
    """Adaptation settings (paper defaults where it gives them).

    Attributes:
      population: TS-CEM candidates rolled out in simulation per iteration (CPU-sized; 1024 on a
        GPU).
      executions: best simulated candidates sent to the robot per iteration (paper: R = 20).
      elites: elites of the executed ones that refit the distribution (paper: 5).
      iterations: TS-CEM iterations per trial.
      init_sigma_beta: initial standard deviation of the step along a direction.
      min_confidence: GAN inversion's success confidence below which a trial is rejected.
      reward_demos: human demonstrations the alignment reward averages over.
      restarts: GAN inversion restarts.
      reward: `REWARDS`, the alignment reward's distance.
    """

    population: int = 64
    executions: int = 20
    elites: int = 5
    iterations: int = 2
    init_sigma_beta: float = 1.0
    min_confidence: float = 0.99
    reward_demos: int = 4
    restarts: int = 8
    reward: str = "outcome"

    def __post_init__(self):
        if self.reward not in REWARDS:
            raise ValueError(f"AdaptConfig.reward '{self.reward}'; valid: {', '.join(REWARDS)}")
        if not 1 <= self.elites <= self.executions <= self.population:
            raise ValueError(
                "AdaptConfig: need 1 <= elites <= executions <= population, got "
                f"{self.elites}, {self.executions}, {self.population}"
            )


__all__ = ["AdaptConfig", "REWARDS"]
