"""Benchmark of one TS-CEM iteration with rollouts and reward included, candidates/s.

One iteration, as the host loop runs it (jitted pieces, one sync at the end):
`TSCEM.ask` (P candidate latents) -> the host loop's candidate evaluation
(`cia_jax.adapt.evaluate.evaluate`, the very function `TrialRunner` and the sharded TS-CEM
call): TrajGAN `generate` (vmap) -> feasible plans (`cia_jax.adapt.feasible`, the
joint-speed-limited path the host executes, including each plan's start-branch search) ->
MJX batched rollout (or, `--rollouts c`, the CPU host's MuJoCo C twin) of every candidate
from its plan's start joints in the scene (`cia_jax.sim.rollout.make_batched_simulator`, one
layout broadcast to the batch, as the host simulates its belief of one scene) -> rotations
unwrapped -> IAAformer alignment fitness against human embeddings
(`cia_jax.adapt.reward.AlignmentReward`) -> `TSCEM.tell`. Weights are freshly initialised (cost does not depend on training). The time
of the first call (compilation) is reported apart; repeated calls compile nothing (asserted).
The rollout alone is also timed, so the share of the simulator is visible.

    python -m benchmarks.tscem [--quick] [--population P] [--out DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import common
from benchmarks.inversion import make_params
from cia_jax.adapt.candidates import candidate_plans
from cia_jax.adapt.evaluate import evaluate, simulator
from cia_jax.adapt.reward import AlignmentReward, embed_batch
from cia_jax.adapt.tscem import TSCEM
from cia_jax.align.model import IAAConfig, init_params
from cia_jax.sim import model, scenes
from cia_jax.sim.rollout import make_batched_simulator
from cia_jax.trajgan.model import TrajGANConfig


def build(
    task: str, population: int, steps: int, substeps: int, quick: bool, rollouts: str = "mjx"
):
    """`(iteration, rollout_only, state, args)` for one benchmark configuration."""
    gan_cfg = dataclasses.replace(
        TrajGANConfig.quick() if quick else TrajGANConfig(), steps=steps, tokens=min(16, steps)
    )
    gan = make_params(gan_cfg)
    iaa_cfg = IAAConfig(window=7, dim=32, heads=2, temporal_layers=1) if quick else IAAConfig()
    iaa = init_params(iaa_cfg, jax.random.key(4))
    humans = jax.tree.map(jnp.asarray, common.random_priors(8, steps, seed=5))
    z_h = embed_batch(iaa, humans, iaa_cfg)
    k = 6
    q, _ = np.linalg.qr(np.random.default_rng(6).normal(size=(8, k)))
    strategy = TSCEM(num_directions=k, population=population, elites=max(1, population // 4))
    state = strategy.init(jnp.asarray(q.T, jnp.float32), jnp.zeros(8))
    layout = scenes.sample_layout(task, jax.random.key(7))
    layouts = jax.tree.map(lambda x: jnp.broadcast_to(x, (population,) + x.shape), layout)
    rollout = make_batched_simulator(task, steps, substeps, rollouts)
    simulate = simulator(task, substeps, rollouts)  # the same rollout, as `evaluate` calls it
    reward = AlignmentReward(iaa, z_h, humans.mask, iaa_cfg)
    dt = substeps * model.TIMESTEP

    def iteration(state, key):
        # Jitted pieces composed on the host (as `cia_jax.adapt.host` does): the rollout is
        # compiled once and shared with `rollout_only`; one sync at the end.
        k_ask, k_fit = jax.random.split(key)
        cand, kk, beta, state = strategy.ask(state, k_ask)
        scored = evaluate(task, dt, simulate, reward, gan, layout, cand, k_fit)
        return strategy.tell(state, kk, beta, scored.fitness), (scored.fitness, scored.success)

    # What `evaluate` rolls out: the feasible plans, each from its carried start joints.
    trajs0 = candidate_plans(gan, strategy.ask(state, jax.random.key(8))[0], dt)[1:]
    rollout_only = lambda: rollout(layouts, *trajs0)
    return iteration, rollout_only, state


def bench(task, population, steps, substeps, quick, rounds, rollouts="mjx"):
    iteration, rollout_only, state = build(task, population, steps, substeps, quick, rollouts)
    keys = jax.random.split(jax.random.key(9), rounds + 2)
    t0 = time.perf_counter()
    common.block(rollout_only())
    rollout_first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    s1, (fit, succ) = common.block(iteration(state, keys[0]))
    first_s = time.perf_counter() - t0
    it_times, ro_times = [], []
    with common.CompileCounter() as cc:
        for r in range(rounds):  # interleaved: iteration, then rollout alone
            it_times.append(common.timed(lambda r=r: iteration(s1, keys[r + 1]), common.block))
            ro_times.append(common.timed(rollout_only, common.block))
    assert cc.count == 0, f"tscem P={population}: {cc.count} compilations on repeated calls"
    med, ro = float(np.median(it_times)), float(np.median(ro_times))
    phys = population * steps * substeps
    return {
        "task": task,
        "population": population,
        "traj_steps": steps,
        "substeps": substeps,
        "rollouts": rollouts,
        "first_call_s": first_s,
        "rollout_first_call_s": rollout_first_s,
        "median_s": med,
        "min_s": min(it_times),
        "rounds": rounds,
        "candidates_per_s": population / med,
        "rollout_median_s": ro,
        "rollout_share": ro / med,
        "physics_steps_per_s_in_iteration": phys / med,
        "rollout_physics_steps_per_s": phys / ro,
        "fitness_finite": bool(np.all(np.isfinite(np.asarray(fit)))),
        "jax_compiles_while_timing": cc.count,
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--task", default="grasp")
    ap.add_argument(
        "--population",
        "--popsize",
        type=int,
        nargs="*",
        default=None,
        help="TS-CEM candidates per iteration (RunConfig.adapt.population)",
    )
    ap.add_argument("--out", default=None)
    ap.add_argument(
        "--rollout-batches",
        type=int,
        nargs="*",
        default=[],
        help="also time bare MJX rollouts at these batches (benchmarks.rollouts.bench_mjx)",
    )
    ap.add_argument(
        "--rollouts",
        choices=("mjx", "c"),
        default="mjx",
        help="candidates rolled out batched in MJX or one by one on MuJoCo C (the CPU host's choice)",
    )
    args = ap.parse_args(argv)
    common.tune_allocator()  # see common.tune_allocator
    gpu = jax.default_backend() == "gpu"
    info = common.device_info()
    if args.quick:
        grid = [(p, 16, 2) for p in (args.population or [8])]
    else:
        grid = [(p, 64, 10) for p in (args.population or ([1024] if gpu else [32]))]
    rows = []
    payload = {
        "rollout_rows": [],
        "benchmark": "tscem",
        "device": info,
        "quick": args.quick,
        "notes": "JAX only. One iteration of jitted pieces: ask -> generate -> feasible plans -> rollout -> IAAformer "
        "reward -> tell. quick: 16 trajectory steps x 2 substeps and small networks.",
        "rows": rows,
    }
    name = "tscem_gpu" if gpu else ("tscem_cpu_quick" if args.quick else "tscem_cpu")
    name += "_c" if args.rollouts == "c" else ""
    for p, steps, sub in grid:
        rounds = 1 if args.rollouts == "c" and p >= 256 else (2 if args.quick else 3)
        row = bench(args.task, p, steps, sub, args.quick, rounds=rounds, rollouts=args.rollouts)
        rows.append(row)
        common.write_json(name, payload, args.out)  # after every row
        print(
            f"tscem {args.task} {args.rollouts} P={p:5d} steps={steps}x{sub} {row['median_s']:8.3f} s/iter "
            f"{row['candidates_per_s']:9.1f} candidates/s rollout share "
            f"{row['rollout_share']:.2f} compile {row['first_call_s']:.1f} s",
            flush=True,
        )
    for b in args.rollout_batches:  # the sim helper's rollout benchmark, same process
        from benchmarks.rollouts import bench_mjx

        payload["rollout_rows"].append(bench_mjx(b, grid[0][1], grid[0][2], repeats=2))
        print(json.dumps(payload["rollout_rows"][-1]), flush=True)
        common.write_json(name, payload, args.out)
    print(f"wrote {common.write_json(name, payload, args.out)}", flush=True)
    return payload


if __name__ == "__main__":
    main()
