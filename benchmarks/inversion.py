"""Benchmark of batched TrajGAN inversion (`cia_jax.trajgan.inversion.invert`), targets/s.

The generator has freshly initialised weights (inversion cost depends on the network's
size, not on its training) and a normaliser fitted to random trajectories; the targets are
contact points of the generator at random latents, moved by 3 cm (per axis), so nearly every target is
reachable and the optimiser does the work a trained model sees. Reported per batch size:
wall time of one `invert` call, targets/s, total gradient steps (and steps/s over all
restarts), the fraction of targets accepted, and XLA's FLOP count of one optimisation
iteration of the pool (the while loop makes a whole-call count meaningless). Repeated calls
compile nothing (asserted).

    python -m benchmarks.inversion [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import common
from cia_jax.trajgan import inversion as inv
from cia_jax.trajgan.contact import contact_point
from cia_jax.trajgan.model import TrajGANConfig
from cia_jax.trajgan.train import generate, init_state, to_params


def make_params(config: TrajGANConfig, seed: int = 0):
    """Untrained `TrajGANParams` with a normaliser fitted to random smooth trajectories."""
    rng = np.random.default_rng(seed)
    data = np.cumsum(rng.normal(0.0, 0.01, (16, config.steps, 7)), axis=1).astype(np.float32)
    data[..., :3] += np.array([0.35, -0.2, 0.0], np.float32)
    data[..., 6] = (data[..., 6] > 0).astype(np.float32)
    return to_params(config, init_state(config, jnp.asarray(data), jax.random.key(seed)))


def make_targets(params, b: int, seed: int = 1) -> jax.Array:
    """`[b, 3]` reachable targets: contact points of random latents plus 3 cm noise per axis (metres)."""
    k1, k2 = jax.random.split(jax.random.key(seed))
    v = inv._project(jax.random.normal(k1, (b, params.config.latent_dim)), inv.MAX_NORM)
    c = jax.jit(jax.vmap(lambda x: contact_point(generate(params, x))))(v)
    return c + 0.03 * jax.random.normal(k2, c.shape)


def bench(params, b: int, restarts: int, max_steps: int, pool: int, bank: int, rounds: int):
    targets = make_targets(params, b)
    kw = dict(restarts=restarts, max_steps=max_steps, pool=pool, bank_size=bank)
    t0 = time.perf_counter()
    res = common.block(inv.invert(params, targets, jax.random.key(2), **kw))
    first_s = time.perf_counter() - t0
    times = []
    with common.CompileCounter() as cc:
        for r in range(rounds):
            t0 = time.perf_counter()
            res = common.block(inv.invert(params, targets, jax.random.key(3 + r), **kw))
            times.append(time.perf_counter() - t0)
    assert cc.count == 0, f"invert B={b}: {cc.count} compilations on repeated calls"
    med = float(np.median(times))
    steps = int(jnp.sum(res.steps))
    # FLOPs of one Adam step of the whole pool (value_and_grad of L_inv over `pool` latents).
    w = min(pool, b * min(restarts, bank))
    grad = jax.jit(jax.vmap(jax.value_and_grad(lambda v, t: inv.inversion_loss(params, v, t))))
    ca = grad.lower(jnp.zeros((w, 8)), jnp.zeros((w, 3))).compile().cost_analysis()
    ca = (ca[0] if isinstance(ca, list) else ca) or {}
    return {
        "B": b,
        **kw,
        "first_call_s": first_s,
        "median_s": med,
        "min_s": min(times),
        "rounds": rounds,
        "targets_per_s": b / med,
        "best_restart_steps_sum": steps,
        "accepted_fraction": float(jnp.mean(inv.accepted(res.confidence))),
        "mean_loss_m": float(jnp.mean(res.loss)),
        "xla_flops_per_pool_step": float(ca.get("flops", 0.0)),
        "jax_compiles_while_timing": cc.count,
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    common.tune_allocator()  # see common.tune_allocator
    gpu = jax.default_backend() == "gpu"
    info = common.device_info()
    config = TrajGANConfig.quick() if args.quick else TrajGANConfig()
    params = make_params(config)
    if args.quick:
        grid = [(16, 2, 200, 32, 256)]
    elif gpu:
        grid = [(b, 8, 1000, p, 4096) for b, p in ((64, 256), (1024, 1024), (4096, 4096))]
    else:
        grid = [(b, 8, 1000, 256, 4096) for b in (16, 64)]
    rows = []
    payload = {
        "benchmark": "inversion",
        "device": info,
        "quick": args.quick,
        "trajgan_config": {k: v for k, v in vars(config).items()},
        "notes": "JAX only (no PyTorch TrajGAN to compare with). Untrained generator, reachable "
        "targets; targets/s depends on convergence (steps), so steps are reported too.",
        "rows": rows,
    }
    name = "inversion_gpu" if gpu else ("inversion_cpu_quick" if args.quick else "inversion_cpu")
    for b, r, steps, pool, bank in grid:
        row = bench(params, b, r, steps, pool, bank, rounds=2 if args.quick else 3)
        rows.append(row)
        common.write_json(name, payload, args.out)  # after every row
        print(
            f"invert B={b:5d} restarts={r} pool={pool:5d} {row['median_s']:8.3f} s "
            f"{row['targets_per_s']:9.1f} targets/s accepted {row['accepted_fraction']:.2f}",
            flush=True,
        )
    print(f"wrote {common.write_json(name, payload, args.out)}", flush=True)
    return payload


if __name__ == "__main__":
    main()
