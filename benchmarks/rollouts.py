"""Physics steps per second of batched grasp rollouts: MJX (jit + vmap) and MuJoCo C.

    python -m benchmarks.rollouts            # CPU, writes benchmarks/results/rollouts_cpu.json
    python -m benchmarks.rollouts --quick    # small shapes, persistent compile cache
    python -m benchmarks.rollouts --gpu      # batches 1024 / 4096 / 16384, MJX impl "jax"
                                             # (and "warp" when importable), rollouts_gpu.json

A rollout is the full closed-loop pipeline of `cia_jax.sim.rollout` (layout applied to the
model, IK at the start, per-row differential IK, `substeps` physics steps per row, priors and
progress recorded). Physics steps per second = batch * rows * substeps / wall time of one
compiled call (the median of `--repeats` calls); compile time (lower + compile) is reported
apart. MuJoCo C is measured two ways: the same rollout through `rollout.rollout_c` (one
environment, controller and observer in jitted JAX on the host), and bare `mujoco.mj_step`
replaying recorded controls (the physics alone, single thread).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from benchmarks import common
from cia_jax.sim import reference, rollout, scenes

TASK = "grasp"
RESULTS = Path(__file__).resolve().parent / "results"


def _inputs(batch: int, steps: int):
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    lays = jax.vmap(lambda k: scenes.sample_layout(TASK, k))(keys)
    trajs = jax.vmap(lambda lay_: reference.reference_trajectory(TASK, lay_, steps))(lays)
    return lays, trajs


def bench_mjx(batch: int, steps: int, substeps: int, repeats: int, impl: str = "jax") -> dict:
    """Times `make_batched_rollout`-style batched MJX rollouts; returns a result row."""
    lays, trajs = _inputs(batch, steps)
    if impl == "jax":
        fn = rollout.make_batched_rollout(TASK, steps, substeps)
    else:
        from mujoco import mjx

        m = mjx.put_model(scenes.mj_model(TASK), impl=impl)
        fn = jax.jit(jax.vmap(lambda lay_, t: rollout.rollout(TASK, m, lay_, t, substeps)))
    t0 = time.perf_counter()
    compiled = fn.lower(lays, trajs).compile()
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = compiled(lays, trajs)
        jax.block_until_ready(out.success)
        times.append(time.perf_counter() - t0)
    run_s = statistics.median(times)
    n = batch * steps * substeps
    return dict(
        engine=f"mjx-{impl}",
        batch=batch,
        rows=steps,
        substeps=substeps,
        physics_steps=n,
        compile_s=compile_s,
        run_s=run_s,
        steps_per_s=n / run_s,
        success_rate=float(np.mean(np.asarray(out.success))),
    )


def replay_mj_step(models, qpos0, ctrl0, ctrl) -> float:
    """Seconds of a bare single-thread `mj_step` replay of controls `ctrl [B, n, nu]` from
    `qpos0 [B, nq]` / `ctrl0 [B, nu]` on `models[b]` (the physics floor: nothing but the
    `mj_step` call in the loop)."""
    t0 = time.perf_counter()
    for b, mj in enumerate(models):
        d = mujoco.MjData(mj)
        d.qpos[:], d.ctrl[:] = qpos0[b], ctrl0[b]
        mujoco.mj_forward(mj, d)
        for c in ctrl[b]:
            d.ctrl[:] = c
            mujoco.mj_step(mj, d)
    return time.perf_counter() - t0


def bench_c(batch: int, steps: int, substeps: int) -> list[dict]:
    """MuJoCo C: batched full rollouts (`make_batched_rollout_c`: jitted controls, threaded
    `mujoco.rollout`, jitted observer) and a bare single-thread `mj_step` replay of the same
    controls (the physics floor)."""
    lays, trajs = _inputs(batch, steps)
    sim = rollout.make_batched_rollout_c(TASK, steps, substeps)
    jax.block_until_ready(sim(lays, trajs).success)  # compile the jitted pieces for this batch
    t0 = time.perf_counter()
    jax.block_until_ready(sim(lays, trajs).success)
    full_s = time.perf_counter() - t0
    qpos0, _, ctrl0, ctrl = rollout._c_controls(TASK, substeps)(lays, jnp.asarray(trajs), None)
    qpos0, ctrl0, ctrl = (np.asarray(x, np.float64) for x in (qpos0, ctrl0, ctrl))
    models = [
        rollout.laid_out_mj_model(TASK, jax.tree_util.tree_map(lambda x, i=i: x[i], lays))
        for i in range(batch)
    ]
    n = batch * steps * substeps
    bare_s = replay_mj_step(models, qpos0, ctrl0, ctrl)
    row = dict(batch=batch, rows=steps, substeps=substeps, physics_steps=n, compile_s=0.0)
    return [
        dict(
            engine=f"mujoco-c batched rollout ({rollout._threads()} threads)",
            run_s=full_s,
            steps_per_s=n / full_s,
            **row,
        ),
        dict(
            engine="mujoco-c mj_step only (1 thread)", run_s=bare_s, steps_per_s=n / bare_s, **row
        ),
    ]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny shapes; warm cache runs < 1 min")
    ap.add_argument("--gpu", action="store_true", help="batches 1024/4096/16384 on the accelerator")
    ap.add_argument("--steps", type=int, default=None, help="trajectory rows per rollout")
    ap.add_argument("--substeps", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=str, default=None)
    args = ap.parse_args(argv)
    common.tune_allocator()  # see common.tune_allocator
    cache = os.environ.get("CIA_JAX_CACHE", str(Path.home() / ".cache" / "cia_jax_xla"))
    jax.config.update("jax_compilation_cache_dir", cache)
    if args.gpu:
        batches, steps, out = (1024, 4096, 16384), args.steps or 100, "rollouts_gpu.json"
    elif args.quick:
        batches, steps, out = (2,), args.steps or 5, "rollouts_cpu_quick.json"
        args.substeps, args.repeats = 5, 1
    else:
        batches, steps, out = (16,), args.steps or 50, "rollouts_cpu.json"
    rows = []
    impls = ["jax"]
    if args.gpu:
        try:
            import mujoco_warp  # noqa: F401

            impls.append("warp")
        except ImportError:
            pass
    for impl in impls:
        for b in batches:
            rows.append(bench_mjx(b, steps, args.substeps, args.repeats, impl))
            print(json.dumps(rows[-1]), flush=True)
    if not args.gpu:
        rows += bench_c(max(batches[0], 2) if args.quick else 8, steps, args.substeps)
        for r in rows[-2:]:
            print(json.dumps(r), flush=True)
    result = dict(
        task=TASK,
        device=str(jax.devices()[0]),
        backend=jax.default_backend(),
        cpu_count=os.cpu_count(),
        machine=platform.machine(),
        jax=jax.__version__,
        mujoco=mujoco.__version__,
        timestep=float(scenes.mj_model(TASK).opt.timestep),
        rows=rows,
    )
    path = Path(args.out) if args.out else RESULTS / out
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1))
    print(f"wrote {path}")
    return result


if __name__ == "__main__":
    jnp.zeros(())  # initialise the backend before timing
    main()
