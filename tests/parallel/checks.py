"""Checks of `cia_jax.parallel` on 8 forced CPU devices, run in a subprocess by the tests.

`XLA_FLAGS=--xla_force_host_platform_device_count=8` only works if it is set before jax is
imported, which pytest's process has already done, so `test_parallel.py` runs

    python tests/parallel/checks.py OUT.json NAME [NAME ...]

which runs the named checks (functions `check_<NAME>`), each raising `AssertionError` on a
mismatch, and writes `{NAME: {"ok": bool, "error": str, "seconds": float}}` to OUT.json.
The references are the single-device code paths (`cia_jax.parallel.tscem.iteration`,
`cia_jax.align.train.train_step`, `cia_jax.trajgan.train.train_step`), which their own tests
compare against numpy, plus numpy for the top-k selection.
"""

from __future__ import annotations

import os

os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=8"
).strip()
os.environ["JAX_PLATFORMS"] = "cpu"

import dataclasses  # noqa: E402
import importlib  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

from cia_jax import checkpoint  # noqa: E402
from cia_jax.adapt.tscem import TSCEM  # noqa: E402
from cia_jax.parallel import data_parallel, mesh  # noqa: E402
from cia_jax.parallel import tscem as ptscem  # noqa: E402

# Float tolerances of "equals the single-device result" (float32, summation order differs):
STATE_RTOL, STATE_ATOL = 1e-6, 1e-6  # TS-CEM refit from identical elites
PARAM_RTOL, PARAM_ATOL = 1e-4, 1e-5  # params after a few optimiser steps


def _close(a, b, rtol, atol, what, key_bias_bound=None):
    """Leafwise allclose; with `key_bias_bound`, attention key biases are only checked to
    `|diff| <= key_bias_bound` (see `check_align_dp` for why)."""
    for (path, x), y in zip(
        jax.tree_util.tree_leaves_with_path(a), jax.tree.leaves(b), strict=True
    ):
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape, f"{what}{jax.tree_util.keystr(path)}: {x.shape} vs {y.shape}"
        if key_bias_bound is not None and "['key']['bias']" in jax.tree_util.keystr(path):
            assert np.abs(x - y).max() <= key_bias_bound, f"{what}{jax.tree_util.keystr(path)}"
            continue
        np.testing.assert_allclose(
            x, y, rtol=rtol, atol=atol, err_msg=f"{what}{jax.tree_util.keystr(path)}"
        )


# --- TS-CEM --------------------------------------------------------------------------------


def _synthetic(aux, latents, key):
    """`-|v - target|^2` with a little key-dependent noise, NaN where `v[0] > 1.5`, and the
    fitness rounded to 0.25 so that ties occur (tie-breaking must match too)."""
    fit = -jnp.sum((latents - aux["target"]) ** 2, axis=-1)
    fit = fit + 0.01 * jax.random.normal(key, ())  # same shift for all: the key is replicated
    fit = jnp.round(fit * 4.0) / 4.0 - 0.1  # (- 0.1: no +-0 ties, which top_k orders by sign)
    return jnp.where(latents[:, 0] > 1.5, jnp.nan, fit)


def _problem(k=5, seed=0):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(8, 8)))
    directions = jnp.asarray(q[:k], jnp.float32)
    v_init = jnp.asarray(rng.normal(size=8), jnp.float32)
    return directions, v_init, {"target": v_init + 1.3 * directions[2]}


def _run_both(strategy, state0, aux, evaluate_fn, m, iters, key=0):
    s1 = s8 = state0
    out = []
    for it in range(iters):
        kk = jax.random.fold_in(jax.random.key(key), it)
        r1 = ptscem.iteration(strategy, s1, kk, evaluate_fn, aux)
        r8 = ptscem.sharded_iteration(strategy, s8, kk, evaluate_fn, m, aux)
        s1, s8 = r1[0], r8[0]
        out.append((r1, r8))
    return out


def _compare_iteration(r1, r8, fit_rtol=0.0, fit_atol=0.0, what=""):
    s1, e1, f1, m1 = r1
    s8, e8, f8, m8 = r8
    np.testing.assert_array_equal(np.asarray(e1), np.asarray(e8), err_msg=f"{what} elite latents")
    np.testing.assert_allclose(
        np.asarray(f1), np.asarray(f8), fit_rtol, fit_atol, err_msg=f"{what} elite fitness"
    )
    _close(s1, s8, STATE_RTOL, STATE_ATOL, f"{what} state")
    assert int(s1.best_k) == int(s8.best_k) and int(s1.generation) == int(s8.generation)
    for name in ("best_fitness", "mean_fitness", "n_finite"):
        np.testing.assert_allclose(
            np.asarray(m1[name]), np.asarray(m8[name]), 1e-6, 1e-6, err_msg=f"{what} metric {name}"
        )


def _numpy_topk(fitness, latents, e):
    """Reference elites: numpy stable sort (NaN last, ties by lower index)."""
    f = np.where(np.isfinite(fitness), fitness, -np.inf)
    order = np.argsort(-f, kind="stable")[:e]
    return latents[order], f[order]


def check_tscem_synthetic():
    directions, v_init, aux = _problem()
    m8 = mesh.make_mesh(8)
    for population, elites in ((64, 5), (16, 5)):  # local top 5 of 8 per device; all 2 per device
        strategy = TSCEM(num_directions=5, population=population, elites=elites)
        state0 = strategy.init(directions, v_init)
        runs = _run_both(strategy, state0, aux, _synthetic, m8, iters=3)
        n_ties = 0
        for it, (r1, r8) in enumerate(runs):
            _compare_iteration(r1, r8, what=f"P={population} it={it}")
            # numpy reference of the selection on the sharded run's own candidates
            s_prev = state0 if it == 0 else runs[it - 1][1][0]
            kk = jax.random.fold_in(jax.random.key(0), it)
            cand = np.asarray(strategy.ask(s_prev, jax.random.split(kk)[0])[0])
            fit = np.asarray(r8[3]["fitness"])
            assert r8[3]["fitness"].sharding.spec == jax.sharding.PartitionSpec("data")
            e_ref, f_ref = _numpy_topk(fit, cand, elites)
            # (re-asked outside the iteration's program: may differ by an ulp of fma)
            np.testing.assert_allclose(np.asarray(r8[1]), e_ref, rtol=0, atol=1e-6)
            np.testing.assert_array_equal(np.asarray(r8[2]), f_ref)
            finite = fit[np.isfinite(fit)]
            n_ties += len(finite) - len(np.unique(finite))
        assert n_ties > 0, "the synthetic fitness should produce ties"
    # A mesh of one device is the single-device iteration.
    strategy = TSCEM(num_directions=5, population=16, elites=4)
    state0 = strategy.init(directions, v_init)
    for r1, r8 in _run_both(strategy, state0, aux, _synthetic, mesh.make_mesh(1), iters=2):
        _compare_iteration(r1, r8, what="mesh of 1")
    try:
        ptscem.sharded_iteration(
            TSCEM(5, population=12, elites=2), state0, jax.random.key(0), _synthetic, m8, aux
        )
    except ValueError as e:
        assert "population" in str(e) and "12" in str(e)
    else:
        raise AssertionError("population 12 on 8 devices must raise")


def _numpy_tell(k, beta, fitness, e, mu_sigma_floor=(0.1, 0.01)):
    """Reference refit (alpha = 0) of `cia_jax.adapt.tscem`: elites by stable sort, ddof 0."""
    f = np.where(np.isfinite(fitness), fitness, -np.inf)
    order = np.argsort(-f, kind="stable")[:e]
    ke, be = k[order].astype(np.float64), beta[order].astype(np.float64)
    return ke.mean(), max(ke.std(), mu_sigma_floor[0]), be.mean(), max(be.std(), mu_sigma_floor[1])


def check_tscem_mjx():
    """The real evaluation (TrajGAN -> MJX -> IAAformer reward) at a tiny shape, 8 devices.

    The sharded iteration is checked against numpy: its elites are the top-k of its own
    `[P]` fitness and the refit distribution is the numpy refit of them; the fitness is
    finite and within the reward's range `[-4, 0]`. It is *not* compared value by value with
    the single-device `iteration`: measured once (2026-12-16, this shape), each piece run
    sharded equals its single-device run (the rollout of identical trajectories: joint angles
    bitwise, tcp within 4e-8 m; the reward of identical priors within 2e-8), but the
    generator's output differs by ~2e-7 between differently fused programs, and the MJX
    rollout of an untrained generator's trajectories amplifies that to fitness differences
    of up to ~35 %, between two single-device programs (the fused iteration vs separately
    jitted pieces) as much as between one and eight devices. The selection logic itself is
    compared exactly with the single-device iteration in `tscem_synthetic`.
    """
    from benchmarks.common import random_priors
    from benchmarks.inversion import make_params
    from cia_jax.adapt.reward import embed_batch
    from cia_jax.align.model import IAAConfig, init_params
    from cia_jax.sim import scenes
    from cia_jax.trajgan.model import TrajGANConfig

    steps = 8
    gan = make_params(TrajGANConfig.quick(steps=steps, tokens=steps))
    iaa_cfg = IAAConfig(window=5, dim=16, heads=2, temporal_layers=1)
    iaa = init_params(iaa_cfg, jax.random.key(4))
    humans = jax.tree.map(jnp.asarray, random_priors(4, steps, seed=5))
    aux = ptscem.MJXAux(
        gan,
        iaa,
        embed_batch(iaa, humans, iaa_cfg),
        humans.mask,
        scenes.sample_layout("grasp", jax.random.key(7)),
    )
    evaluate = ptscem.make_mjx_evaluate("grasp", 2, iaa_cfg, n_demos=2)
    assert ptscem.make_mjx_evaluate("grasp", 2, iaa_cfg, n_demos=2) is evaluate
    directions, v_init, _ = _problem(k=4)
    strategy = TSCEM(num_directions=4, population=8, elites=3)  # 1 per device
    state = strategy.init(directions, v_init * 0.3)
    m8 = mesh.make_mesh(8)
    for it in range(2):
        kk = jax.random.fold_in(jax.random.key(0), it)
        new, elites, elite_fit, met = ptscem.sharded_iteration(
            strategy, state, kk, evaluate, m8, aux
        )
        _, k, beta, _ = strategy.ask(state, jax.random.split(kk)[0])
        k, beta = np.asarray(k), np.asarray(beta)
        fit = np.asarray(met["fitness"])
        assert np.isfinite(fit).all() and (fit <= 0).all() and (fit >= -4).all(), fit
        order = np.argsort(-fit, kind="stable")[:3]
        np.testing.assert_array_equal(np.asarray(elite_fit), fit[order])
        ref = _numpy_tell(k, beta, fit, 3)
        got = (new.mu_k, new.sigma_k, new.mu_beta, new.sigma_beta)
        np.testing.assert_allclose(np.asarray(got, np.float64), ref, rtol=1e-5, atol=1e-6)
        cand = np.asarray(v_init * 0.3)[None] + beta[:, None] * np.asarray(directions)[k]
        np.testing.assert_allclose(np.asarray(elites), cand[order], atol=1e-5)
        if fit.max() > float(state.best_fitness):  # improved: the best is this elite
            assert int(new.best_k) == k[order[0]]
        assert int(new.generation) == it + 1
        np.testing.assert_allclose(float(met["best_fitness"]), fit.max(), rtol=1e-6)
        state = new
    print(f"tscem_mjx: fitness {fit.round(4).tolist()}")


def _reachable_gan(steps):
    """An untrained generator whose raw output is scattered around a reachable grasp pose
    (the mean of a recorded G(v_init), tests/adapt/data): realistic plans. Around the random
    default normaliser's unreachable poses the IK lands on clamped, rounding-sensitive
    solutions (seen: 8-device and 1-device programs then differ by up to 0.8 m in the plans,
    and the fitness by up to 35 %, `check_tscem_mjx`)."""
    from benchmarks.inversion import make_params
    from cia_jax.trajgan.data import Normalizer
    from cia_jax.trajgan.model import TrajGANConfig

    rec = Path(__file__).parents[1] / "adapt" / "data" / "grasp_trial2_generated.json"
    mean = np.asarray(json.loads(rec.read_text())["generated"], np.float32).mean(axis=0)
    mean[6] = 0.0
    std = np.asarray([0.02, 0.02, 0.02, 0.05, 0.05, 0.05, 1.0], np.float32)
    gan = make_params(TrajGANConfig.quick(steps=steps, tokens=steps))
    return gan.replace(norm=Normalizer(mean=jnp.asarray(mean), std=jnp.asarray(std)))


def check_tscem_plans():
    """The evaluation's first stage, `candidate_plans`, traced in a program over a population
    sharded on 8 devices, gives the host loop's feasible plans and start joints (the same
    function run as two jitted calls on one device): plans within 1e-5 m / rad, start joints
    on the same branch (within 1e-4 rad). No rollouts: the fast half of `tscem_evaluate`."""
    from cia_jax.adapt.candidates import candidate_plans

    steps, dt = 8, 0.04
    gan = _reachable_gan(steps)
    latents = jax.random.normal(jax.random.key(3), (16, 8)) * 0.5
    m8 = mesh.make_mesh(8)
    sharded = jax.jit(lambda g, v: candidate_plans(g, v, dt))(
        mesh.replicate(gan, m8), mesh.shard_batch(latents, m8)
    )
    assert len(sharded[1].sharding.device_set) == 8, sharded[1].sharding
    gens, plans, starts = candidate_plans(gan, latents, dt)
    np.testing.assert_allclose(np.asarray(sharded[0]), np.asarray(gens), atol=1e-5)
    np.testing.assert_allclose(np.asarray(sharded[1]), np.asarray(plans), atol=1e-5)
    np.testing.assert_allclose(np.asarray(sharded[2]), np.asarray(starts), atol=1e-4)
    print(
        f"tscem_plans: max plan diff {np.abs(np.asarray(sharded[1]) - np.asarray(plans)).max():.2e}"
    )


def check_tscem_evaluate():
    """The sharded TS-CEM scores the plans the host loop executes, with the host's fitness.

    One `sharded_iteration` over 8 devices (`make_mjx_evaluate` in `shard_map`: the host
    loop's evaluation traced, MJX rollouts) returns the evaluation of its candidates; the host
    loop's own evaluation of the same candidates (`TrialRunner.evaluate`: jitted pieces on one
    device, its `simulate` the host's batched MJX rollout) gives the same `G(v)` and feasible
    plans (1e-5), start joints (1e-4 rad), rollout tcp (1e-4 m) and fitness (1e-4 absolute;
    the reward lies in [-4, 0]); the iteration's elites are the top of that fitness. (The
    candidates are asked again outside the iteration's program: within an ulp.)
    """
    from benchmarks.common import random_priors
    from cia_jax.adapt.evaluate import simulator
    from cia_jax.adapt.host import AdaptConfig, Learned, TrialRunner
    from cia_jax.adapt.reward import embed_batch
    from cia_jax.align.model import IAAConfig, init_params
    from cia_jax.sim import model as sim_model
    from cia_jax.sim import scenes

    steps, substeps, task = 8, 2, "grasp"
    gan = _reachable_gan(steps)
    iaa_cfg = IAAConfig(window=5, dim=16, heads=2, temporal_layers=1)
    iaa = init_params(iaa_cfg, jax.random.key(4))
    humans = jax.tree.map(jnp.asarray, random_priors(4, steps, seed=5))
    z_h = embed_batch(iaa, humans, iaa_cfg)
    layout = scenes.sample_layout(task, jax.random.key(7))
    directions, v_init, _ = _problem(k=4)
    learned = Learned(iaa, iaa_cfg, gan, directions, z_h, humans.mask)
    simulate = simulator(task, substeps, "mjx")  # the host's batched MJX rollout
    dt = substeps * sim_model.TIMESTEP
    host = TrialRunner(
        task, learned, AdaptConfig(n_demos=2), simulate, None, None, None, plan_dt=dt
    )
    aux = ptscem.MJXAux(gan, iaa, z_h, humans.mask, layout)
    evaluate = ptscem.make_mjx_evaluate(task, substeps, iaa_cfg, n_demos=2)
    m8 = mesh.make_mesh(8)
    key = jax.random.key(11)

    strategy = TSCEM(num_directions=4, population=8, elites=3)
    state = strategy.init(directions, v_init * 0.3)
    new, elites, elite_fit, met = ptscem.sharded_iteration(strategy, state, key, evaluate, m8, aux)
    sharded = met["evaluation"]
    assert len(sharded.plans.sharding.device_set) == 8, sharded.plans.sharding
    np.testing.assert_array_equal(np.asarray(met["fitness"]), np.asarray(sharded.fitness))
    k_ask, k_eval = jax.random.split(key)
    cand = strategy.ask(state, k_ask)[0]
    ref = host.evaluate(cand, layout, k_eval)
    for name, atol in (("generated", 1e-5), ("plans", 1e-5), ("starts", 1e-4)):
        x, y = np.asarray(getattr(sharded, name)), np.asarray(getattr(ref, name))
        np.testing.assert_allclose(x, y, atol=atol, err_msg=name)
    x, y = np.asarray(sharded.priors.wrist_pos), np.asarray(ref.priors.wrist_pos)
    np.testing.assert_allclose(x, y, atol=1e-4, err_msg="rollout tcp")
    fit, fit_host = np.asarray(sharded.fitness), np.asarray(ref.fitness)
    assert np.isfinite(fit).all() and (fit <= 0).all() and (fit >= -4).all(), fit
    np.testing.assert_allclose(fit, fit_host, rtol=0, atol=1e-4, err_msg="fitness")
    order = np.argsort(-fit, kind="stable")[:3]
    np.testing.assert_array_equal(np.asarray(elite_fit), fit[order])
    np.testing.assert_allclose(np.asarray(elites), np.asarray(cand)[order], atol=1e-6)
    d_plan = np.abs(np.asarray(sharded.plans) - np.asarray(ref.plans)).max()
    print(
        f"tscem_evaluate: max plan diff {d_plan:.2e}, fitness diff {np.abs(fit - fit_host).max():.2e}"
    )


# --- data-parallel training ----------------------------------------------------------------


def _align_setup():
    from cia_jax.align import train as T
    from cia_jax.align.model import IAAConfig
    from cia_jax.priors.format import pad_batch
    from tests.align.align_fixtures import make_video

    rng = np.random.default_rng(0)
    data = pad_batch([make_video(rng, int(n)) for n in rng.integers(14, 22, 6)])
    cfg = T.get_config(
        model=IAAConfig(window=5, dim=16, heads=2, temporal_layers=1),
        frames=6,
        pairs=8,
        epochs=2,
        steps_per_epoch=3,
        warmup=1,
    )
    return cfg, data


def check_align_dp(method="tcc"):
    """Three data-parallel steps equal three `train_step`s.

    Default run: the TCC loss (2 embeddings per pair; the compile of the hindsight loss's 4
    embeddings takes minutes on a loaded 2-core CPU); `align_dp_iaa` (slow) runs the IAAformer
    loss. Tolerance: rtol 1e-4, atol 1e-6 on every parameter and optimiser moment, except the
    attention *key* biases: softmax is invariant to them, so their gradient is zero in exact
    arithmetic and pure rounding noise in float32, which Adam's normalisation turns into
    steps of up to the learning rate that differ between the two summation orders; for them
    only `|diff| <= steps * lr` is asserted.
    """
    from cia_jax.align import train as T

    cfg, data = _align_setup()
    cfg = dataclasses.replace(cfg, method=method)
    m8 = mesh.make_mesh(8)
    state0 = T.init_state(cfg, jax.random.key(0))
    ref = jax.jit(T.train_step, static_argnames="cfg")
    dp = data_parallel.make_align_step(cfg, m8)
    s1, s8 = state0, mesh.replicate(state0, m8)
    for i in range(3):
        k = jax.random.fold_in(jax.random.key(1), i)
        s1, met1 = ref(s1, data, k, cfg=cfg)
        s8, met8 = dp(s8, data, k)
        np.testing.assert_allclose(float(met8["loss"]), float(met1["loss"]), 1e-5, 1e-6)
        np.testing.assert_allclose(float(met8["grad_norm"]), float(met1["grad_norm"]), 1e-4, 1e-6)
    assert int(s8.step) == 3
    diff, moved = 0.0, 0.0
    for (path, a), b, c, mu1, mu8 in zip(
        jax.tree_util.tree_leaves_with_path(s1.params),
        jax.tree.leaves(s8.params),
        jax.tree.leaves(state0.params),
        jax.tree.leaves(s1.opt_state[1][0].mu),
        jax.tree.leaves(s8.opt_state[1][0].mu),
        strict=True,
    ):
        name = jax.tree_util.keystr(path)
        a, b, c = np.asarray(a), np.asarray(b), np.asarray(c)
        if "['key']['bias']" in name:
            assert np.abs(a - b).max() <= 3 * cfg.lr, name
            continue
        np.testing.assert_allclose(b, a, PARAM_RTOL, 1e-6, err_msg=f"align {name}")
        np.testing.assert_allclose(
            np.asarray(mu8), np.asarray(mu1), PARAM_RTOL, 1e-6, err_msg=f"align adam mu {name}"
        )
        diff, moved = max(diff, np.abs(a - b).max()), max(moved, np.abs(a - c).max())
    assert moved > 1000 * diff, (moved, diff)  # the steps moved the params; DP agrees
    leaf = jax.tree.leaves(s8.params)[0]
    assert leaf.sharding.is_fully_replicated and len(leaf.sharding.device_set) == 8
    print(f"align_dp {method}: max |params diff| {diff:.2e}, max |update| {moved:.2e}")


def check_align_dp_iaa():
    check_align_dp("iaa")


def check_align_epoch_dp():
    """The epoch (`lax.scan`) version equals `make_epoch_fn` (slow: two more compiles)."""
    from cia_jax.align import train as T

    cfg, data = _align_setup()
    m8 = mesh.make_mesh(8)
    e1, _ = T.make_epoch_fn(cfg)(T.init_state(cfg, jax.random.key(0)), data, jax.random.key(2))
    s8 = mesh.replicate(T.init_state(cfg, jax.random.key(0)), m8)
    e8, _ = data_parallel.make_align_epoch_fn(cfg, m8)(s8, data, jax.random.key(2))
    _close(
        e1.params,
        e8.params,
        PARAM_RTOL,
        1e-6,
        "align epoch params",
        key_bias_bound=cfg.steps_per_epoch * cfg.lr,
    )


def _trajgan_setup():
    from cia_jax.trajgan.model import TrajGANConfig
    from tests.trajgan.trajgan_fixture import dataset

    data, _ = dataset(32, 0, steps=16)
    cfg = TrajGANConfig.quick(
        steps=16,
        tokens=8,
        batch_size=16,
        fc_widths=(16, 16, 16),
        d_model=8,
        mlp_dim=16,
        layers=1,
        d_widths=(32, 16),
        d_hidden=16,
        chunk=2,
    )
    return cfg, jnp.asarray(data)


def check_trajgan_dp():
    G = importlib.import_module("cia_jax.trajgan.train")  # the package re-exports `train`

    cfg, data = _trajgan_setup()
    m8 = mesh.make_mesh(8)
    state0 = G.init_state(cfg, data, jax.random.key(0))
    ref = jax.jit(G.train_step, static_argnums=0)
    dp = data_parallel.make_trajgan_step(cfg, m8)
    s1, s8 = state0, mesh.replicate(state0, m8)
    for i in range(3):
        k = jax.random.fold_in(jax.random.key(1), i)
        batch = data[jax.random.randint(jax.random.fold_in(k, 7), (16,), 0, 32)]
        s1, met1 = ref(cfg, s1, batch, k)
        s8, met8 = dp(s8, batch, k)
        _close(met1, met8, 1e-4, 1e-5, f"trajgan metrics step {i}")
    bound = 3 * max(cfg.lr_g, cfg.lr_d)  # 3 Adam steps (the generator has attention too)
    for name in ("g_params", "g_ema", "d_params", "g_opt", "d_opt"):
        _close(
            getattr(s1, name),
            getattr(s8, name),
            PARAM_RTOL,
            PARAM_ATOL,
            f"trajgan {name}",
            key_bias_bound=bound,
        )


def check_trajgan_chunk_dp():
    """The chunk (`lax.scan`) version equals `train_chunk`."""
    G = importlib.import_module("cia_jax.trajgan.train")  # the package re-exports `train`

    cfg, data = _trajgan_setup()
    m8 = mesh.make_mesh(8)
    state0 = G.init_state(cfg, data, jax.random.key(0))
    c1, _ = G._train_chunk_jit(cfg, state0, data, jax.random.key(3))
    c8, _ = data_parallel.make_trajgan_chunk_fn(cfg, m8)(
        mesh.replicate(state0, m8), data, jax.random.key(3)
    )
    bound = cfg.chunk * max(cfg.lr_g, cfg.lr_d)
    _close(c1.g_params, c8.g_params, PARAM_RTOL, PARAM_ATOL, "trajgan chunk g_params", bound)
    _close(c1.d_params, c8.d_params, PARAM_RTOL, PARAM_ATOL, "trajgan chunk d_params", bound)


# --- checkpoints and meshes ----------------------------------------------------------------


def check_checkpoint():
    from jax.sharding import PartitionSpec as P

    from cia_jax.align import train as T
    from cia_jax.align.model import IAAConfig

    cfg = T.get_config(model=IAAConfig(window=5, dim=16, heads=2, temporal_layers=1))
    m8 = mesh.make_mesh(8)
    state = mesh.replicate(T.init_state(cfg, jax.random.key(0)), m8)
    batch = mesh.shard_batch(jnp.arange(16 * 3, dtype=jnp.float32).reshape(16, 3), m8)
    tree = {"state": state, "batch": batch}
    with tempfile.TemporaryDirectory() as tmp:
        mngr = checkpoint.manager(Path(tmp) / "ckpt", keep=2)
        checkpoint.save(mngr, 5, tree)
        back = checkpoint.restore(mngr, None, checkpoint.abstract_like(tree))
        _close(tree, back, 0, 0, "restored")
        for a, b in zip(jax.tree.leaves(tree), jax.tree.leaves(back), strict=True):
            assert b.sharding == a.sharding, (a.sharding, b.sharding)
        assert back["batch"].sharding.spec == P("data")
        assert len(back["batch"].addressable_shards) == 8
        assert back["batch"].addressable_shards[3].data.shape == (2, 3)
        # Onto another mesh (4 devices, batch sharded) and onto one device.
        m4 = mesh.make_mesh(4)
        target = {
            "state": checkpoint.abstract_like(state, mesh.replicated(m4)),
            "batch": checkpoint.abstract_like(batch, mesh.batch_sharding(m4)),
        }
        back4 = checkpoint.restore(mngr, 5, target)
        _close(tree, back4, 0, 0, "restored onto 4 devices")
        assert back4["batch"].addressable_shards[0].data.shape == (4, 3)
        one = jax.sharding.SingleDeviceSharding(jax.devices()[0])
        back1 = checkpoint.restore(mngr, 5, checkpoint.abstract_like(tree, one))
        _close(tree, back1, 0, 0, "restored onto one device")
        assert back1["batch"].sharding == one
        try:
            checkpoint.restore(mngr, 6, checkpoint.abstract_like(tree))
        except FileNotFoundError as e:
            assert "step 6" in str(e)
        else:
            raise AssertionError("missing step must raise")
        mngr.close()


def check_sim_robot_on_host():
    """The simulated robot computes on the host CPU where JAX's default device is another
    (an accelerator; here forced CPU device 5 stands in for it): its execution's priors live
    on `jax.devices("cpu")[0]`, equal bit for bit those of an execution with the plain
    default, and a program on the other device takes them as input."""
    from cia_jax.hardware.sim_robot import SimRobot
    from cia_jax.sim import reference, scenes

    lay = scenes.sample_layout("grasp", jax.random.PRNGKey(0))
    traj = np.asarray(reference.reference_trajectory("grasp", lay, 64))
    robot = SimRobot("grasp", substeps=20, seed=1)
    want = robot.execute(traj, lay, execution_id="t000/i0/e000")
    other = jax.devices()[5]
    with jax.default_device(other):
        lay_other = jax.tree.map(lambda x: jnp.asarray(np.asarray(x)), lay)
        assert jax.tree.leaves(lay_other)[0].devices() == {other}
        got = SimRobot("grasp", substeps=20, seed=1).execute(
            traj, lay_other, execution_id="t000/i0/e000"
        )
        assert got.priors.wrist_pos.devices() == {jax.devices("cpu")[0]}, got.priors.wrist_pos
        used = jax.jit(lambda p: p.wrist_pos.sum())(got.priors)
        assert used.devices() == {other}, used.devices()
    for (path, a), b in zip(
        jax.tree_util.tree_leaves_with_path(want.priors), jax.tree.leaves(got.priors), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=str(path))
    timing = ("seconds",)
    assert want.success == got.success
    assert {k: v for k, v in want.info.items() if k not in timing} == {
        k: v for k, v in got.info.items() if k not in timing
    }


def check_mesh():
    assert jax.device_count() == 8
    m = mesh.make_mesh()
    assert m.size == 8 and m.axis_names == ("data",)
    assert mesh.make_mesh(3, axis="x").axis_names == ("x",)
    for bad in (0, 9):
        try:
            mesh.make_mesh(bad)
        except ValueError as e:
            assert "n_devices" in str(e)
        else:
            raise AssertionError(f"make_mesh({bad}) must raise")
    x = mesh.shard_batch(np.arange(24.0).reshape(8, 3), m)
    assert [s.data.shape for s in x.addressable_shards] == [(1, 3)] * 8
    np.testing.assert_array_equal(np.asarray(x), np.arange(24.0).reshape(8, 3))
    try:
        mesh.shard_batch(np.zeros((6, 2)), m)
    except ValueError as e:
        assert "6" in str(e)
    else:
        raise AssertionError("6 rows on 8 devices must raise")
    assert mesh.initialize_distributed(environ={}) is False


def main(argv):
    out, names = Path(argv[0]), argv[1:]
    results = {}
    for name in names:
        t0 = time.perf_counter()
        try:
            globals()[f"check_{name}"]()
            results[name] = {"ok": True, "error": "", "seconds": time.perf_counter() - t0}
        except Exception:  # reported to the test, which fails with the traceback
            results[name] = {
                "ok": False,
                "error": traceback.format_exc(),
                "seconds": time.perf_counter() - t0,
            }
        print(
            f"{name}: {'ok' if results[name]['ok'] else 'FAILED'} {results[name]['seconds']:.1f} s",
            flush=True,
        )
        out.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
