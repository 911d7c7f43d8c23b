"""What bounds `total_loss` on a CPU: its batched matrix products alone, JAX (XLA) vs PyTorch vs numpy.

`total_loss` forward+backward of B pairs needs these batched GEMMs per pair (M frames of i,
N of j, K = M + N + 2M keys, D = 128). `impl="fused"` (`cia_jax.align.losses`, the list above
`_fused_fwd`):

| pass | product | shape (per pair) |
|---|---|---|
| fwd | `P_X = z_i @ z_X^T`, one per partner X in {i, j, a, o} | `[M, D] x [D, M or N]` (K columns in all) |
| fwd | `u = alpha @ z_j` | `[M, N] x [N, D]` |
| fwd | `W = alpha @ P_ij^T` (the cycle back, through the similarities) | `[M, N] x [N, M]` |
| bwd | `d_alpha = d_W @ P_ij` | `[M, M] x [M, N]` |
| bwd | `d_P_ij += d_W^T @ alpha` | `[M, M] x [M, N]` |
| bwd | `V = u @ z_j^T` (through `|u|`) | `[M, D] x [D, N]` |
| bwd | `d z_j += (cu alpha)^T @ u` (through `|u|`) | `[N, M] x [M, D]` |
| bwd | `d z_i = (d_P_ii + d_P_ii^T) @ z_i + sum_X d_P_X @ z_X` (queries, four parts) | `[M, K] x [K, D]` |
| bwd | `d z_{j,a,o} = [d_P_ij, d_P_ia, d_P_io]^T @ z_i` (keys) | `[K - M, M] x [M, D]` |

`products(m, n, variant)` also lists the first kernel of issue #21 (`"fused_v1"`, 2026-12-17:
one product against the concatenated keys, and the symmetric block's key side as its own
product), the kernel before issue #21 (`"fused_old"`: the cycle back as `z_hat @ z_i_n^T`, D
deep, whose backward is two more D-wide products) and JAX autodiff's
(`"autodiff"`: two backward products per forward product). This script times each product of
one variant batched over B (JAX: `einsum` under `jit`; torch: `bmm`; numpy: `matmul`, its
BLAS) in interleaved rounds in one process, and the same flops as ONE GEMM in JAX
(`[B r, k] x [k, c]`: what XLA:CPU's GEMM reaches when it is not batched), and reports the sums:
the time `total_loss` forward+backward cannot beat in that framework whatever is fused around
the products.

    python -m benchmarks.gemm [--batch 64] [--m 64] [--variant fused] [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import common

D = 128


VARIANTS = ("fused", "fused_v1", "fused_old", "autodiff")


def products(m: int, n: int, variant: str = "fused", d: int = D) -> list[tuple[str, int, int, int]]:
    """`(name, rows, inner, cols)` of the GEMMs of one pair of a `total_loss` variant."""
    k = m + n + 2 * m
    if variant == "fused":
        return [
            ("fwd P_ii", m, d, m),
            ("fwd P_ij", m, d, n),
            ("fwd P_ia", m, d, m),
            ("fwd P_io", m, d, m),
            ("fwd u", m, n, d),
            ("fwd W", m, n, m),
            ("bwd d_alpha", m, m, n),
            ("bwd d_Pij", m, m, n),
            ("bwd V", m, d, n),
            ("bwd d_zj", n, m, d),
            ("bwd d_zi(ii)", m, m, d),
            ("bwd d_zi(ij)", m, n, d),
            ("bwd d_zi(ia)", m, m, d),
            ("bwd d_zi(io)", m, m, d),
            ("bwd d_keys", k - m, m, d),
        ]
    fwd = [("fwd s", m, d, k), ("fwd u", m, n, d)]
    if variant == "fused_v1":
        return fwd + [
            ("fwd w", m, n, m),
            ("bwd d_a", m, m, n),
            ("bwd d_sij", m, m, n),
            ("bwd v", m, d, n),
            ("bwd d_zj", n, m, d),
            ("bwd d_zi", m, k, d),
            ("bwd d_keys", k, m, d),
        ]
    fwd = fwd + [("fwd r", m, d, m)]
    if variant == "fused_old":
        return fwd + [
            ("bwd d_zhat", m, m, d),
            ("bwd d_alpha", m, d, n),
            ("bwd d_zj", n, m, d),
            ("bwd d_zin", m, k + m, d),
            ("bwd d_keys", k - m, m, d),
        ]
    if variant == "autodiff":
        return fwd + [
            ("bwd d_zin(s)", m, k, d),
            ("bwd d_keys(s)", k, m, d),
            ("bwd d_alpha", m, d, n),
            ("bwd d_zj", n, m, d),
            ("bwd d_zhat", m, m, d),
            ("bwd d_zin(r)", m, m, d),
        ]
    raise ValueError(f"gemm.products: variant must be one of {VARIANTS}, got {variant!r}")


def flops(m: int, n: int, variant: str = "fused", d: int = D) -> float:
    """Matrix-product flops (`2 rows inner cols`) of one pair, forward+backward."""
    return sum(2.0 * r * k * c for _, r, k, c in products(m, n, variant, d))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.gemm",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--m", type=int, default=64)
    ap.add_argument("--variant", choices=VARIANTS, default="fused", help="whose products")
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--out", default=None)
    ap.add_argument("--no-numpy", action="store_true", help="skip numpy's matmul")
    ap.add_argument("--quick", action="store_true", help="3 rounds (for benchmarks.run --quick)")
    args = ap.parse_args(argv)
    if args.quick:
        args.rounds = 3
    common.tune_allocator()
    info = common.device_info()
    peaks = common.cpu_peaks() if jax.default_backend() == "cpu" else None
    torch_ok = common.have_torch()
    if torch_ok:
        import torch

        torch.set_num_threads(info["cpu_cores"])
    b, rng = args.batch, np.random.default_rng(0)
    rows, tot = [], {}
    f = jax.jit(lambda x, y: jnp.einsum("bmk,bkn->bmn", x, y))
    one = jax.jit(lambda x, y: x.reshape(-1, x.shape[-1]) @ y[0])  # same flops, one GEMM
    for name, r, k, c in products(args.m, args.m, args.variant):
        a = rng.standard_normal((b, r, k)).astype(np.float32)
        w = rng.standard_normal((b, k, c)).astype(np.float32)
        ja, jw = jnp.asarray(a), jnp.asarray(w)
        impls = {
            "jax": (lambda ja=ja, jw=jw: f(ja, jw), common.block),
            "jax_one_gemm": (lambda ja=ja, jw=jw: one(ja, jw), common.block),
        }
        if not args.no_numpy:
            impls["numpy"] = (lambda a=a, w=w: np.matmul(a, w), lambda out: out)
        if torch_ok:
            ta, tw = torch.from_numpy(a), torch.from_numpy(w)
            impls["torch"] = (lambda ta=ta, tw=tw: torch.bmm(ta, tw), lambda out: out)
            np.testing.assert_allclose(
                np.asarray(f(ja, jw)), torch.bmm(ta, tw).numpy(), rtol=1e-3, atol=1e-3
            )
        if not args.no_numpy:
            np.testing.assert_allclose(np.asarray(f(ja, jw)), a @ w, rtol=1e-3, atol=1e-3)
        for fn, sync in impls.values():
            sync(fn())
        with common.CompileCounter() as cc:
            times = common.interleaved(impls, rounds=args.rounds, target_s=0.2)
        assert cc.count == 0, f"{name}: {cc.count} compilations while timing"
        fl = 2.0 * b * r * k * c
        row = {"product": name, "shape": [b, r, k, c], "flops": fl}
        for key, v in times.items():
            row[key] = {"median_s": v["median_s"], "gflops_per_s": fl / v["median_s"] / 1e9}
            tot[key] = tot.get(key, 0.0) + v["median_s"]
        rows.append(row)
        line = " ".join(
            f"{key} {row[key]['median_s'] * 1e3:7.3f} ms ({row[key]['gflops_per_s']:6.1f} GF/s)"
            for key in times
        )
        print(f"{name:12s} [{b}x{r}x{k}]@[{k}x{c}]  {line}", flush=True)
    gflop = sum(r["flops"] for r in rows) / 1e9
    print(
        f"sum ({gflop:.2f} GFLOP, {args.variant}): "
        + ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in tot.items())
    )
    payload = {
        "benchmark": "gemm",
        "device": info,
        "peaks": peaks,
        "variant": args.variant,
        "batch": b,
        "m": args.m,
        "d": D,
        "rows": rows,
        "sum_s": tot,
        "sum_gflop": gflop,
        "flops_per_pair": {v: flops(args.m, args.m, v) for v in VARIANTS},
        "notes": "jax_one_gemm: the same flops as one [B rows, inner] x [inner, cols] "
        "GEMM (not the same result): XLA:CPU's GEMM speed without the batch",
    }
    name = f"gemm_{jax.default_backend()}" + ("_quick" if args.quick else "")
    name += "" if args.variant == "fused" else f"_{args.variant}"
    path = common.write_json(name, payload, args.out)
    print(f"wrote {path}")
    return payload


if __name__ == "__main__":
    main()
