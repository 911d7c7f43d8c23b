"""Multi-device scaling: TS-CEM candidates/s and IAAformer training pairs/s, 1 vs n devices.

Strong scaling: the same total work (`--population` candidates per TS-CEM iteration, `--pairs`
pairs per training step) on a mesh of the first `n` local devices, for each `n` in
`--devices` (default: 1 and all). Per device count:

- `cia_jax.parallel.tscem.sharded_iteration` with the real evaluation
  (`make_mjx_evaluate`, the host loop's `cia_jax.adapt.evaluate.evaluate`: TrajGAN generate
  -> feasible plans -> MJX rollout -> IAAformer `alignment_fitness`),
  candidates split over devices, only the elites gathered;
- `cia_jax.parallel.data_parallel.make_align_step`, pairs split over devices, gradients
  all-reduced (`pmean`).

Weights are freshly initialised (cost does not depend on training). Compilation (the first
call) is reported apart; the device counts are timed in interleaved rounds and repeated calls
compile nothing (asserted). `speedup` = rate(n) / rate(1); `efficiency` = speedup / n.

On a CPU with `XLA_FLAGS=--xla_force_host_platform_device_count=8` the "devices" share the
same cores: such a run only proves the script works; it is not a scaling result.

    python -m benchmarks.scaling [--quick] [--devices 1 2 4 8] [--population P] [--pairs B]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import common
from benchmarks.inversion import make_params
from cia_jax.adapt.reward import embed_batch
from cia_jax.adapt.tscem import TSCEM
from cia_jax.align import train as align_train
from cia_jax.align.model import IAAConfig, init_params
from cia_jax.parallel import data_parallel, mesh
from cia_jax.parallel import tscem as ptscem
from cia_jax.sim import scenes
from cia_jax.trajgan.model import TrajGANConfig


def tscem_setup(task: str, population: int, steps: int, substeps: int, quick: bool):
    """`(strategy, state, evaluate_fn, aux)` of one TS-CEM configuration."""
    gan_cfg = dataclasses.replace(
        TrajGANConfig.quick() if quick else TrajGANConfig(), steps=steps, tokens=min(16, steps)
    )
    iaa_cfg = IAAConfig(window=7, dim=32, heads=2, temporal_layers=1) if quick else IAAConfig()
    iaa = init_params(iaa_cfg, jax.random.key(4))
    humans = jax.tree.map(jnp.asarray, common.random_priors(8, steps, seed=5))
    aux = ptscem.MJXAux(
        make_params(gan_cfg),
        iaa,
        embed_batch(iaa, humans, iaa_cfg),
        humans.mask,
        scenes.sample_layout(task, jax.random.key(7)),
    )
    q, _ = np.linalg.qr(np.random.default_rng(6).normal(size=(8, 6)))
    strategy = TSCEM(
        num_directions=6, population=population, elites=max(1, min(20, population // 4))
    )
    state = strategy.init(jnp.asarray(q.T, jnp.float32), jnp.zeros(8))
    return strategy, state, ptscem.make_mjx_evaluate(task, substeps, iaa_cfg), aux


def bench_tscem(task, population, steps, substeps, quick, devices, rounds) -> list[dict]:
    strategy, state, evaluate, aux = tscem_setup(task, population, steps, substeps, quick)
    keys = jax.random.split(jax.random.key(9), rounds + 1)
    meshes = {n: mesh.make_mesh(n) for n in devices}
    run = lambda n, k: ptscem.sharded_iteration(strategy, state, k, evaluate, meshes[n], aux)
    first = {}
    for n in devices:
        t0 = time.perf_counter()
        out = common.block(run(n, keys[0]))
        first[n] = time.perf_counter() - t0
        fit = np.asarray(out[3]["fitness"])
    times = {n: [] for n in devices}
    with common.CompileCounter() as cc:
        for r in range(rounds):  # interleaved over device counts
            for n in devices:
                times[n].append(common.timed(lambda n=n, r=r: run(n, keys[r + 1]), common.block))
    assert cc.count == 0, f"scaling tscem: {cc.count} compilations on repeated calls"
    rows = []
    for n in devices:
        med = float(np.median(times[n]))
        rows.append(
            {
                "what": "tscem_iteration",
                "devices": n,
                "population": population,
                "per_device": population // n,
                "traj_steps": steps,
                "substeps": substeps,
                "first_call_s": first[n],
                "median_s": med,
                "min_s": min(times[n]),
                "rounds": rounds,
                "candidates_per_s": population / med,
                "fitness_finite": bool(np.all(np.isfinite(fit))),
                "jax_compiles_while_timing": cc.count,
            }
        )
    return _speedups(rows, "candidates_per_s")


def bench_align(pairs, videos, frames, method, quick, devices, rounds) -> list[dict]:
    model = align_train.get_config(quick=True).model if quick else align_train.TrainConfig().model
    cfg = align_train.get_config(pairs=pairs, frames=frames, method=method, model=model)
    data = jax.tree.map(jnp.asarray, common.random_priors(videos, 120 if not quick else 40))
    state0 = align_train.init_state(cfg, jax.random.key(0))
    keys = [jax.random.fold_in(jax.random.key(2), i) for i in range(64)]  # no indexing ops later
    impls, first = {}, {}
    for n in devices:
        m = mesh.make_mesh(n)
        step = data_parallel.make_align_step(cfg, m)
        st, dat = mesh.replicate(state0, m), mesh.replicate(data, m)
        t0 = time.perf_counter()
        common.block(step(st, dat, keys[0]))
        first[n] = time.perf_counter() - t0
        it = iter(range(10**9))
        impls[n] = (
            lambda step=step, st=st, dat=dat, it=it, keys=keys: step(st, dat, keys[next(it) % 64]),
            common.block,
        )
    with common.CompileCounter() as cc:
        res = common.interleaved(impls, rounds=rounds, target_s=0.2)
    assert cc.count == 0, f"scaling align: {cc.count} compilations while timing"
    rows = []
    for n in devices:
        rows.append(
            {
                "what": "align_train_step",
                "devices": n,
                "pairs": pairs,
                "per_device": pairs // n,
                "frames": frames,
                "videos": videos,
                "method": method,
                "model": dataclasses.asdict(cfg.model),
                "first_call_s": first[n],
                **res[n],
                "pairs_per_s": pairs / res[n]["median_s"],
                "jax_compiles_while_timing": cc.count,
            }
        )
    return _speedups(rows, "pairs_per_s")


def _speedups(rows: list[dict], rate: str) -> list[dict]:
    base = next((r[rate] for r in rows if r["devices"] == 1), None)
    for r in rows:
        r["speedup_vs_1"] = r[rate] / base if base else None
        r["efficiency"] = r["speedup_vs_1"] / r["devices"] if base else None
    return rows


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny shapes (proves the script runs)")
    ap.add_argument(
        "--devices",
        type=int,
        nargs="*",
        default=None,
        help="device counts (default: 1 and all local devices)",
    )
    ap.add_argument(
        "--population", "--popsize", type=int, default=None, help="TS-CEM candidates per iteration"
    )
    ap.add_argument("--pairs", type=int, default=None, help="training pairs per step")
    ap.add_argument("--task", default="grasp")
    ap.add_argument("--method", default="iaa", help="alignment loss (a key of peers.METHODS)")
    ap.add_argument("--skip", choices=["tscem", "align"], nargs="*", default=[])
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    common.tune_allocator()  # see common.tune_allocator
    n_all = jax.local_device_count()
    devices = sorted(set(args.devices or [1, n_all]))
    if not all(1 <= n <= n_all for n in devices):
        ap.error(f"--devices: each count must be in [1, {n_all}], got {devices}")
    lcm = int(np.lcm.reduce(devices))
    gpu = jax.default_backend() == "gpu"
    population = args.population or lcm * (2 if args.quick else (1024 if gpu else 8))
    pairs = args.pairs or lcm * (1 if args.quick else (64 if gpu else 2))
    for name, v in (("--population", population), ("--pairs", pairs)):
        if v % lcm:
            ap.error(f"{name}: {v} is not divisible by every device count {devices}")
    steps, substeps = (8, 2) if args.quick else (64, 10)
    info = common.device_info()
    forced = "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", "")
    payload = {
        "benchmark": "scaling",
        "device": info,
        "local_devices": n_all,
        "forced_host_devices": forced,
        "quick": args.quick,
        "notes": "Strong scaling (fixed total work) over meshes of the first n local devices. "
        "cia_jax.parallel.tscem.sharded_iteration (TrajGAN -> feasible plans -> MJX -> IAAformer reward, "
        "candidates sharded, elites gathered) and data_parallel.make_align_step (pairs "
        "sharded, pmean gradients). "
        + ("Forced host devices share the same CPU cores: NOT a scaling result. " if forced else "")
        + ("quick: 8 trajectory rows x 2 substeps, small networks." if args.quick else ""),
        "rows": [],
    }
    name = "scaling_gpu" if gpu else ("scaling_cpu_quick" if args.quick else "scaling_cpu")
    rounds = 2 if args.quick else 5
    if "tscem" not in args.skip:
        rows = bench_tscem(args.task, population, steps, substeps, args.quick, devices, rounds)
        payload["rows"] += rows
        common.write_json(name, payload, args.out)
        for r in rows:
            print(
                f"tscem P={population} devices={r['devices']} {r['median_s']:.3f} s/iter "
                f"{r['candidates_per_s']:.1f} candidates/s speedup {r['speedup_vs_1']:.2f} "
                f"compile {r['first_call_s']:.1f} s",
                flush=True,
            )
    if "align" not in args.skip:
        frames, videos = (8, 12) if args.quick else (24, 24)
        rows = bench_align(pairs, videos, frames, args.method, args.quick, devices, rounds)
        payload["rows"] += rows
        for r in rows:
            print(
                f"align pairs={pairs} devices={r['devices']} {r['median_s'] * 1e3:.1f} ms "
                f"{r['pairs_per_s']:.1f} pairs/s speedup {r['speedup_vs_1']:.2f} "
                f"compile {r['first_call_s']:.1f} s",
                flush=True,
            )
    print(f"wrote {common.write_json(name, payload, args.out)}", flush=True)
    return payload


if __name__ == "__main__":
    main()
