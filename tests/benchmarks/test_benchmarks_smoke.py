"""Smoke tests of the benchmark code (tiny shapes; the benchmarks themselves never run here).

The peer implementations must compute the same losses as `cia_jax.align.losses`, otherwise
the timings compare different things; the torch part is skipped when torch is absent.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks import common
from benchmarks import losses as bench_losses

B, M, N, D = 3, 6, 5, 16


def _inputs(seed=0):
    rng = np.random.default_rng(seed)
    return [rng.standard_normal((B, k, D)).astype(np.float32) for k in (M, N, M, M)]


def _jax_losses(name, xs):
    f = jax.vmap(bench_losses._pair_fn(name))
    return np.asarray(f(*[jnp.asarray(x) for x in xs[: bench_losses.N_ARGS[name]]]))


@pytest.mark.parametrize("name", bench_losses.LOSSES)
def test_numpy_peer_matches_jax(name):
    from benchmarks import torch_losses as TL  # the numpy part needs no torch

    xs = _inputs()
    f, n = TL.NUMPY_LOSSES[name]
    np.testing.assert_allclose(f(*xs[:n]), _jax_losses(name, xs), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("name", bench_losses.LOSSES)
def test_torch_peer_matches_jax_values_and_grads(name):
    torch = pytest.importorskip("torch")
    from benchmarks import torch_losses as TL

    xs = _inputs(1)
    f, n = TL.TORCH_LOSSES[name]
    zs = [torch.tensor(x, dtype=torch.float64, requires_grad=True) for x in xs[:n]]
    out = f(*zs)
    grads = torch.autograd.grad(out.sum(), zs)
    np.testing.assert_allclose(out.detach().numpy(), _jax_losses(name, xs), rtol=1e-4, atol=1e-5)
    jf = jax.grad(
        lambda *z: jnp.sum(jax.vmap(bench_losses._pair_fn(name))(*z)), argnums=tuple(range(n))
    )
    jg = jf(*[jnp.asarray(x) for x in xs[:n]])
    for g, h in zip(jg, grads, strict=True):
        np.testing.assert_allclose(np.asarray(g), h.numpy(), rtol=1e-3, atol=1e-5)


def test_compile_counter_counts_new_shapes_only():
    f = jax.jit(lambda x: jnp.sin(x) * 2.0)
    x3, x4 = jnp.ones(3), jnp.ones(4)
    f(x3).block_until_ready()
    with common.CompileCounter() as cc:
        f(x3).block_until_ready()
    assert cc.count == 0
    with common.CompileCounter() as cc:
        f(x4).block_until_ready()
    assert cc.count == 1


def test_bench_one_without_torch_reports_rates_and_no_recompilation():
    peaks = {"fp32": 1e11, "bytes_per_s": 1e10}
    row = bench_losses.bench_one(
        "total",
        "fwd+bwd",
        2,
        8,
        "float32",
        device="cpu",
        torch_ok=False,
        compile_it=False,
        numpy_it=False,
        peaks=peaks,
        rounds=2,
        target_s=0.001,
        precision="default",
    )
    jx = row["impls"]["jax"]
    assert row["jax_compiles_while_timing"] == 0
    assert jx["median_s"] > 0 and np.isclose(jx["pairs_per_s"], 2 / jx["median_s"])
    # The counted FLOPs are at least the three matrix products of the shared pass (x3 for bwd).
    matmul = 2 * 8 * (4 * 8) * 128 + 2 * 8 * 8 * 129 + 2 * 8 * 8 * 128
    assert 3 * matmul <= row["flops_per_pair"] <= 3 * 1.3 * matmul


@pytest.mark.parametrize(
    "flags, isa, per_cycle",
    [
        ({"sse2", "avx", "avx2", "fma", "avx512f"}, "avx512f", 64.0),
        ({"sse2", "avx", "avx2", "fma"}, "avx2", 32.0),
        ({"sse2", "avx", "avx2"}, "avx2", 16.0),
        ({"sse2"}, "sse2", 8.0),
        (set(), "scalar", 2.0),
    ],
)
def test_vector_isa_from_cpuinfo_flags(flags, isa, per_cycle):
    v = common.vector_isa(frozenset(flags))
    assert v["isa"] == isa and v["flop_per_cycle"] == per_cycle


def test_cpu_peaks_state_the_detected_isa(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx avx2 fma\n")
    assert common.vector_isa(common.cpu_flags(str(cpuinfo)))["isa"] == "avx2"
    assert common.cpu_flags(str(tmp_path / "absent")) == frozenset()
    peaks = common.cpu_peaks()
    vec = peaks["vector_isa"]
    assert vec["isa"] == common.vector_isa(common.cpu_flags())["isa"]
    assert vec["isa"] in peaks["note"] and peaks["fp32"] > 0
    assert peaks["tf32"] == peaks["bf16"] == peaks["fp32"]


def test_gpu_rows_run_on_the_cpu_at_tiny_sizes(tmp_path, capsys):
    # The code path of the GPU rows (fp32, TF32, bf16; --gpu-grid with replaced sizes).
    payload = bench_losses.main(
        [
            "--gpu-grid",
            "--batches",
            "2",
            "--lengths",
            "4",
            "--rounds",
            "1",
            "--no-torch",
            "--out",
            str(tmp_path),
        ]
    )
    assert payload["errors"] == []
    got = {(r["mode"], r["dtype"], r["precision"]) for r in payload["rows"]}
    want = {
        (mo, dt, pr)
        for mo in ("fwd", "fwd+bwd")
        for dt, pr in (("float32", "default"), ("float32", "tf32"), ("bfloat16", "default"))
    }
    assert got == want
    assert all(
        r["B"] == 2 and r["M"] == 4 and r["jax_compiles_while_timing"] == 0 for r in payload["rows"]
    )
    assert payload["peaks"]["vector_isa"]["isa"] == payload["device"]["cpu_vector_isa"]
    # The CPU kind (family, model) and the ISA / thread settings in force are recorded.
    assert isinstance(payload["device"]["env"], dict)
    assert {"cpu_family", "cpu_model"} <= set(payload["device"]) or not Path(
        "/proc/cpuinfo"
    ).exists()
    assert (tmp_path / "losses_cpu_gpu_grid.json").exists()
    sizes = {(b, m) for _, _, b, m, _, _ in bench_losses.gpu_rows()}
    assert sizes == {(4096, 64), (4096, 128), (16384, 64), (16384, 128)}


def test_help_documents_the_gpu_rows(capsys):
    with pytest.raises(SystemExit):
        bench_losses.main(["--help"])
    out = capsys.readouterr().out
    for word in ("--gpu-grid", "--batches", "--lengths", "16,384", "TF32", "bf16"):
        assert word in out, word


def test_gemm_flop_counts_of_the_variants():
    from benchmarks import gemm

    m, n, d = 64, 48, 128
    k = m + n + 2 * m
    fwd_old = 2 * (m * d * k + m * n * d + m * d * m)
    want = {
        "autodiff": 3 * fwd_old,
        "fused_old": fwd_old
        + 2 * (m * m * d + m * d * n + n * m * d + m * (k + m) * d + (k - m) * m * d),
        "fused_v1": 2 * (m * d * k + m * n * d + m * n * m)
        + 2 * (2 * m * m * n + m * d * n + n * m * d + m * k * d + k * m * d),
        "fused": 2 * (m * d * k + m * n * d + m * n * m)
        + 2 * (2 * m * m * n + m * d * n + n * m * d + m * k * d + (k - m) * m * d),
    }
    for variant, flops in want.items():
        assert gemm.flops(m, n, variant, d) == flops, variant
    with pytest.raises(ValueError, match="variant must be one of"):
        gemm.products(m, n, "cuda")


@pytest.mark.slow
def test_tscem_bench_runs_the_host_evaluation_without_recompiling():
    """`benchmarks.tscem` at a tiny shape on the MuJoCo C twin: the host loop's evaluation
    (`cia_jax.adapt.evaluate.evaluate`) inside, finite fitness, nothing compiled while timing
    (the bench asserts it; a host piece recompiled per call would fail it)."""
    from benchmarks import tscem

    row = tscem.bench("grasp", 4, 8, 2, True, rounds=1, rollouts="c")
    assert row["fitness_finite"] and row["jax_compiles_while_timing"] == 0
    assert row["candidates_per_s"] > 0 and 0 < row["rollout_share"]
