"""What bounds `total_loss` on a CPU: its batched matrix products alone, JAX (XLA) vs PyTorch.

`total_loss` forward+backward of B pairs needs at least these batched GEMMs per pair (M = N,
K = M + N + 2M keys, D = 128; the backward of a product is two products, and the `s_ii` block
is symmetric, so its two backward products fold into one):

| pass | product | shape (per pair) |
|---|---|---|
| fwd | `s = z_i_n @ keys^T` | `[M, D] x [D, K]` |
| fwd | `u = alpha @ z_j` | `[M, N] x [N, D]` |
| fwd | `r = z_hat @ z_i_n^T` | `[M, D] x [D, M]` |
| bwd | `d z_hat = g_r @ z_i_n` | `[M, M] x [M, D]` |
| bwd | `d alpha = d_u @ z_j^T` | `[M, D] x [D, N]` |
| bwd | `d z_j += alpha^T @ d_u` | `[N, M] x [M, D]` |
| bwd | `d z_i_n = [d_s, g_r^T] @ [keys; z_hat]` | `[M, K + M] x [K + M, D]` |
| bwd | `d keys_rest = d_s_rest^T @ z_i_n` | `[K - M, M] x [M, D]` |

This script times each of them batched over B (JAX: `einsum` under `jit`; torch: `bmm`) in
interleaved rounds in one process, and reports their sum: the time `total_loss`
forward+backward cannot beat in that framework whatever is fused around the products.

    python -m benchmarks.gemm [--batch 64] [--m 64] [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import common

D = 128


def products(m: int, n: int, d: int = D) -> list[tuple[str, int, int, int]]:
    """`(name, rows, inner, cols)` of the minimal GEMM set above (one pair)."""
    k = m + n + 2 * m
    return [
        ("fwd s", m, d, k),
        ("fwd u", m, n, d),
        ("fwd r", m, d, m),
        ("bwd d_zhat", m, m, d),
        ("bwd d_alpha", m, d, n),
        ("bwd d_zj", n, m, d),
        ("bwd d_zin", m, k + m, d),
        ("bwd d_keys", k - m, m, d),
    ]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--m", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--out", default=None)
    ap.add_argument("--quick", action="store_true", help="3 rounds (for benchmarks.run --quick)")
    args = ap.parse_args(argv)
    if args.quick:
        args.rounds = 3
    common.tune_allocator()
    info = common.device_info()
    torch_ok = common.have_torch()
    if torch_ok:
        import torch

        torch.set_num_threads(info["cpu_cores"])
    b, rng = args.batch, np.random.default_rng(0)
    rows, tot = [], {"jax": 0.0, "torch": 0.0}
    f = jax.jit(lambda x, y: jnp.einsum("bmk,bkn->bmn", x, y))
    for name, r, k, c in products(args.m, args.m):
        a = rng.standard_normal((b, r, k)).astype(np.float32)
        w = rng.standard_normal((b, k, c)).astype(np.float32)
        ja, jw = jnp.asarray(a), jnp.asarray(w)
        impls = {"jax": (lambda ja=ja, jw=jw: f(ja, jw), common.block)}
        if torch_ok:
            ta, tw = torch.from_numpy(a), torch.from_numpy(w)
            impls["torch"] = (lambda ta=ta, tw=tw: torch.bmm(ta, tw), lambda out: out)
            np.testing.assert_allclose(
                np.asarray(f(ja, jw)), torch.bmm(ta, tw).numpy(), rtol=1e-3, atol=1e-3
            )
        for fn, sync in impls.values():
            sync(fn())
        with common.CompileCounter() as cc:
            times = common.interleaved(impls, rounds=args.rounds, target_s=0.2)
        assert cc.count == 0, f"{name}: {cc.count} compilations while timing"
        flops = 2.0 * b * r * k * c
        row = {"product": name, "shape": [b, r, k, c], "flops": flops}
        for key, v in times.items():
            row[key] = {"median_s": v["median_s"], "gflops_per_s": flops / v["median_s"] / 1e9}
            tot[key] += v["median_s"]
        rows.append(row)
        line = " ".join(
            f"{key} {row[key]['median_s'] * 1e3:7.3f} ms ({row[key]['gflops_per_s']:6.1f} GFLOP/s)"
            for key in times
        )
        print(f"{name:12s} [{b}x{r}x{k}]@[{k}x{c}]  {line}", flush=True)
    gflop = sum(r["flops"] for r in rows) / 1e9
    print(
        f"sum ({gflop:.2f} GFLOP): "
        + ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in tot.items() if v)
    )
    payload = {"benchmark": "gemm", "device": info, "batch": b, "m": args.m, "d": D, "rows": rows,
               "sum_s": tot, "sum_gflop": gflop}  # fmt: skip
    name = f"gemm_{jax.default_backend()}" + ("_quick" if args.quick else "")
    path = common.write_json(name, payload, args.out)
    print(f"wrote {path}")
    return payload


if __name__ == "__main__":
    main()
