"""Benchmark of the alignment losses: JAX (`cia_jax.align.losses`) vs PyTorch vs numpy
(over 400 lines because the correctness checks, the four timed back ends and the GPU grid
share one interleaved round loop and one results record).

For every loss (`tcc`, `hic`, `monotonic`, `total`), mode (`fwd`: per-pair losses;
`fwd+bwd`: the summed loss and its gradients with respect to every input embedding), batch
`B` of pairs (JAX: `jax.vmap` of the one-pair function; torch: batched `bmm`) and length
`M = N`, with `D = 128`:

- checks that JAX and torch give the same losses (and gradients) within a tolerance, then
- times JAX (jit), torch eager, `torch.compile` (a subset: compiling is slow) and numpy
  (forward only, CPU only) in interleaved rounds, and
- asserts that the timed JAX calls compile nothing.

FLOPs and bytes per pair are counted here (`flops_bytes`): matrix products as `2 m n k`,
each elementwise operation (add, multiply, exp, log, max, ...) as one flop; the backward
pass is counted as twice the forward; bytes are the compulsory traffic (inputs read,
losses or gradients written). The fraction of roofline is
`max(flops / peak_flops, bytes / peak_bw) / measured_time`; the peaks are in the JSON.

    python -m benchmarks.losses [--quick | --short] [--out DIR] [--budget-s S] [--rounds R]
                                [--gpu-grid] [--batches B ...] [--lengths M ...]

The GPU rows (`gpu_rows`): `total_loss` in fp32 (true fp32 products), TF32 (JAX DEFAULT
precision, torch `allow_tf32`) and bf16 inputs, forward and forward+backward, at
B = 4096 and 16,384 pairs and M = N = 64 and 128. They are added to the grid when JAX's
backend is a GPU; `--gpu-grid` times only them, on any backend (on a CPU, TF32 is plain
fp32), and `--batches` / `--lengths` replace their sizes (a CPU smoke test uses tiny ones).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import itertools
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import common
from cia_jax.align import losses as L

D = 128
T = 0.1
LOSSES = ("tcc", "hic", "monotonic", "total")
N_ARGS = {"tcc": 2, "hic": 4, "monotonic": 2, "total": 4}


def _pair_fn(name: str, impl: str = "auto"):
    """One-pair JAX loss `(z_i, z_j[, z_a, z_o]) -> scalar` (`impl`: `total_loss`'s)."""
    if name == "tcc":
        return lambda zi, zj: L.tcc_loss(zi, zj, T)
    if name == "hic":
        return lambda zi, zj, za, zo: L.hic_loss(zi, zj, za, zo, T)
    if name == "monotonic":
        return lambda zi, zj: L.monotonic_loss(zi, zj, T)
    return lambda zi, zj, za, zo: L.total_loss(zi, zj, za, zo, T, impl=impl)[0]


def other_impl() -> str:
    """The `total_loss` implementation that `impl="auto"` does not pick on this backend."""
    return "autodiff" if L.auto_impl() == "fused" else "fused"


def jax_fn(name: str, mode: str, impl: str = "auto"):
    """Jitted batched JAX function of `[B, M, D]` inputs (`fwd`: `[B]`; else `(sum, grads)`)."""
    batched = jax.vmap(_pair_fn(name, impl))
    if mode == "fwd":
        return jax.jit(batched)
    n = N_ARGS[name]
    return jax.jit(jax.value_and_grad(lambda *z: jnp.sum(batched(*z)), argnums=tuple(range(n))))


def flops_bytes(name: str, mode: str, m: int, n: int, d: int, itemsize: int) -> tuple[float, float]:
    """Useful FLOPs and compulsory bytes of ONE pair (see the module docstring)."""
    norm = lambda rows: 3.0 * rows * d
    if name == "tcc":
        f = (
            norm(m + n)
            + 2 * m * n * d
            + 5 * m * n
            + 2 * m * n * d
            + norm(m)
            + 2 * m * m * d
            + 5 * m * m
        )
    elif name == "hic":
        keys = 3 * m + n
        f = norm(keys) + 2 * m * keys * d + m * n + 4 * m * keys
    elif name == "monotonic":
        f = norm(m + n) + 2 * m * n * d + 5 * m * n + 2 * m * n + m
    else:
        keys = 3 * m + n
        f = (
            norm(keys)
            + 2 * m * keys * d
            + 5 * m * n
            + 2 * m * n * (d + 1)
            + norm(m)
            + 2 * m * m * d
            + 5 * m * m
            + m * n
            + 4 * m * keys
        )
    rows = {"tcc": m + n, "monotonic": m + n}.get(name, 3 * m + n)
    in_bytes = rows * d * itemsize
    if mode == "fwd":
        return f, in_bytes + 4
    return 3.0 * f, 2.0 * in_bytes + 4


def _inputs(b: int, m: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.standard_normal((b, m, D)).astype(np.float32) for _ in range(4)]


def _torch_impls(name, mode, xs, device, dtype, compile_it):
    """`{label: (fn, sync)}` for torch eager (and compiled) on `device`."""
    import torch

    from benchmarks import torch_losses as TL

    f, n = TL.TORCH_LOSSES[name]
    tdt = {"float32": torch.float32, "bfloat16": torch.bfloat16}[dtype]
    zs = [torch.tensor(x, device=device, dtype=tdt, requires_grad=mode != "fwd") for x in xs[:n]]
    sync = (lambda out: torch.cuda.synchronize()) if device == "cuda" else (lambda out: out)
    impls, outs = {}, {}
    variants = [("torch_eager", f)]
    if compile_it:
        variants.append(("torch_compile", torch.compile(f, dynamic=False)))
    for label, g in variants:
        if mode == "fwd":

            def run(g=g):
                with torch.no_grad():
                    return g(*zs)

        else:

            def run(g=g):
                loss = g(*zs).sum()
                return (loss, *torch.autograd.grad(loss, zs))

        t0 = time.perf_counter()
        out = run()
        sync(out)
        run()
        sync(out)
        outs[label] = (out, time.perf_counter() - t0)
        impls[label] = (run, sync)
    return impls, outs


def _to_np(x) -> np.ndarray:
    if hasattr(x, "detach"):
        return x.detach().float().cpu().numpy()
    return np.asarray(jnp.asarray(x, jnp.float32))


def _check(name, mode, dtype, jax_out, torch_out, precision="default") -> float:
    """Asserts JAX and torch agree; returns the max abs difference of the losses.

    TF32 rows (`precision="tf32"`, float32 storage, 10-bit mantissa products in both
    frameworks, rounded differently) get a tolerance of their own: on an H200 the two
    frameworks' TF32 gradients differed by up to 4.5e-3 where fp32's 2e-4 was asked
    (2026-12-20), which is TF32's rounding, not a wrong gradient."""
    if mode == "fwd":
        a, b = _to_np(jax_out), _to_np(torch_out)
        pairs = [(a, b)]
    else:
        val, grads = jax_out
        pairs = [(_to_np(val), _to_np(torch_out[0]))]
        pairs += [(_to_np(g), _to_np(h)) for g, h in zip(grads, torch_out[1:], strict=True)]
    tol = {"float32": (2e-3, 2e-4), "bfloat16": (1e-1, 5e-2)}[dtype]  # (rtol, atol)
    if precision == "tf32":
        tol = (2e-2, 1e-2)
    if dtype == "bfloat16":  # compare batch means: bf16 rounding moves argmaxes and ties
        pairs = [(np.mean(a), np.mean(b)) for a, b in pairs[:1]]
    for k, (a, b) in enumerate(pairs):
        if not np.allclose(a, b, rtol=tol[0], atol=tol[1] * max(1.0, float(np.max(np.abs(b))))):
            raise AssertionError(
                f"{name} {mode} {dtype}: JAX and torch differ in output {k}: "
                f"max |diff| = {float(np.max(np.abs(a - b))):.3g}"
            )
    return float(np.max(np.abs(pairs[0][0] - pairs[0][1])))


def bench_one(
    name,
    mode,
    b,
    m,
    dtype,
    *,
    device,
    torch_ok,
    compile_it,
    numpy_it,
    peaks,
    rounds,
    target_s,
    precision,
):
    """Checks and times one configuration; returns a result row."""
    xs = _inputs(b, m)
    n = N_ARGS[name]
    jdt = jnp.dtype(dtype)
    zs = [jnp.asarray(x, jdt) for x in xs[:n]]
    f = jax_fn(name, mode)
    t0 = time.perf_counter()
    jout = common.block(f(*zs))
    compile_s = time.perf_counter() - t0
    impls = {"jax": (lambda: f(*zs), common.block)}
    if name == "total" and mode != "fwd":  # the other gradient implementation, same run
        alt = other_impl()
        g = jax_fn(name, mode, alt)
        common.block(g(*zs))
        impls[f"jax_{alt}"] = (lambda: g(*zs), common.block)
    row = {
        "loss": name,
        "mode": mode,
        "B": b,
        "M": m,
        "N": m,
        "D": D,
        "dtype": dtype,
        "precision": precision,
        "jax_impl": L.auto_impl(),
        "jax_first_call_s": compile_s,
    }
    if torch_ok:
        timpls, touts = _torch_impls(name, mode, xs, device, dtype, compile_it)
        check = functools.partial(_check, name, mode, dtype, precision=precision)
        row["max_abs_diff_vs_torch"] = check(jout, touts["torch_eager"][0])
        for label in [k for k in impls if k.startswith("jax_")]:
            check(impls[label][0](), touts["torch_eager"][0])
        if "torch_compile" in touts:
            check(jout, touts["torch_compile"][0])
            row["torch_compile_first_calls_s"] = touts["torch_compile"][1]
        impls.update(timpls)
    if numpy_it and mode == "fwd":
        from benchmarks import torch_losses as TL

        g = TL.NUMPY_LOSSES[name][0]
        ref = g(*xs[:n])
        np.testing.assert_allclose(np.asarray(jout), ref, rtol=2e-3, atol=2e-4)
        impls["numpy"] = (lambda: g(*xs[:n]), lambda out: out)
    with common.CompileCounter() as cc:
        times = common.interleaved(impls, rounds=rounds, target_s=target_s)
    assert cc.count == 0, f"{name} {mode} B={b} M={m}: {cc.count} JAX compilations while timing"
    row["jax_compiles_while_timing"] = cc.count
    fl, by = flops_bytes(name, mode, m, m, D, jdt.itemsize)
    peak_f = peaks[
        {"float32": "fp32" if precision != "tf32" else "tf32", "bfloat16": "bf16"}[dtype]
    ]
    roof_s = b * max(fl / peak_f, by / peaks["bytes_per_s"])
    row["flops_per_pair"], row["bytes_per_pair"] = fl, by
    row["roofline_s"] = roof_s
    row["impls"] = {}
    for k, v in times.items():
        row["impls"][k] = {
            **v,
            "pairs_per_s": b / v["median_s"],
            "roofline_fraction": roof_s / v["median_s"],
            "gflops_per_s": b * fl / v["median_s"] / 1e9,
        }
    jt = times["jax"]["median_s"]
    row["speedup_vs"] = {k: v["median_s"] / jt for k, v in times.items() if k != "jax"}
    return row


GPU_BATCHES = (4096, 16384)
GPU_LENGTHS = (64, 128)
GPU_DTYPES = ("float32", "tf32", "bfloat16")


def gpu_rows(batches=GPU_BATCHES, lengths=GPU_LENGTHS):
    """`(name, mode, B, M, dtype, torch_compile?)` of the GPU rows: `total_loss`, fp32 / TF32 /
    bf16, both modes; torch.compile on the first (smallest B, M) fp32 pair of rows."""
    first = (min(batches), min(lengths))
    for b, m, dtype, mode in itertools.product(batches, lengths, GPU_DTYPES, ("fwd+bwd", "fwd")):
        yield "total", mode, b, m, dtype, dtype == "float32" and (b, m) == first


def grid(quick: bool, gpu: bool, short: bool = False):
    """Configurations `(name, mode, B, M, dtype, torch_compile?)`, most important first.

    `short`: the acceptance row first (B = 4096 on a GPU, 64 on the CPU, M = N = 64, with
    torch.compile), then a cross-section of the grid, for a short lease or a quick check.
    """
    if short:
        big = 4096 if gpu else 64
        yield "total", "fwd+bwd", big, 64, "float32", True
        yield "total", "fwd", big, 64, "float32", True
        for b in (1024, 64, 1) if gpu else (1,):
            for mode in ("fwd+bwd", "fwd"):
                yield "total", mode, b, 64, "float32", False
        for name in ("tcc", "hic", "monotonic"):
            for mode in ("fwd+bwd", "fwd"):
                yield name, mode, big, 64, "float32", False
        for m in (32, 128):
            yield "total", "fwd+bwd", big, m, "float32", False
        return
    if quick:
        for name, mode in itertools.product(LOSSES, ("fwd", "fwd+bwd")):
            for b in (1, 64):
                yield name, mode, b, 64, "float32", name == "total" and b == 64
        return
    batches = (4096, 1024, 64, 1) if gpu else (1024, 64, 1)
    big = batches[0]
    for m in (64, 32, 128):
        for name, b, mode in itertools.product(
            ("total", "tcc", "hic", "monotonic"), batches, ("fwd+bwd", "fwd")
        ):
            comp = (name == "total" and m == 64 and b >= (1024 if gpu else 64)) or (
                mode == "fwd+bwd" and m == 64 and b == big and not gpu
            )
            yield name, mode, b, m, "float32", comp


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.losses",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--quick", action="store_true", help="small CPU grid (< 2 minutes)")
    ap.add_argument("--out", default=None, help="results folder (default benchmarks/results)")
    ap.add_argument("--no-torch", action="store_true", help="skip the torch comparisons")
    ap.add_argument("--no-compile", action="store_true", help="skip torch.compile")
    ap.add_argument("--budget-s", type=float, default=1e9, help="stop torch.compile after this")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--short", action="store_true", help="acceptance row + a cross-section")
    ap.add_argument(
        "--gpu-grid",
        action="store_true",
        help="time only the GPU rows (total_loss fp32, TF32 and bf16, fwd and fwd+bwd, "
        f"B in {GPU_BATCHES}, M = N in {GPU_LENGTHS}) on whatever backend JAX has; on a GPU "
        "they are added to every grid without this flag; on a CPU TF32 is plain fp32",
    )
    ap.add_argument(
        "--batches",
        type=int,
        nargs="+",
        default=list(GPU_BATCHES),
        help="batch sizes B of the GPU rows (default %(default)s)",
    )
    ap.add_argument(
        "--lengths",
        type=int,
        nargs="+",
        default=list(GPU_LENGTHS),
        help="sequence lengths M = N of the GPU rows (default %(default)s)",
    )
    ap.add_argument(
        "--no-tune-allocator",
        action="store_true",
        help="leave glibc's malloc thresholds as they are (see common.tune_allocator)",
    )
    args = ap.parse_args(argv)
    if not args.no_tune_allocator:
        common.tune_allocator()
    gpu = jax.default_backend() == "gpu"
    info = common.device_info()
    torch_ok = common.have_torch() and not args.no_torch
    device = "cpu"
    if torch_ok:
        import torch

        if gpu:
            if not torch.cuda.is_available():
                raise SystemExit("benchmarks.losses: JAX sees a GPU but torch has no CUDA")
            device = "cuda"
            torch.backends.cuda.matmul.allow_tf32 = False  # fp32 rows: true fp32 in both
            torch.backends.cudnn.allow_tf32 = False
        else:
            torch.set_num_threads(info["cpu_cores"])
    elif not args.no_torch:
        print(
            "benchmarks.losses: torch is not installed; torch comparisons skipped", file=sys.stderr
        )
    peaks = common.gpu_peaks(info["device_kind"]) if gpu else common.cpu_peaks()
    rows, errors, t_start = [], [], time.perf_counter()
    target_s = 0.02 if gpu else 0.3  # CPU: several calls a sample, not one
    if min(args.batches + args.lengths) < 1:
        raise SystemExit("benchmarks.losses: --batches and --lengths must be positive")
    extra = list(gpu_rows(tuple(args.batches), tuple(args.lengths)))
    if args.gpu_grid:
        configs = extra
    else:
        configs = list(grid(args.quick, gpu, args.short)) + (extra if gpu else [])
    name = "losses_gpu" if gpu else ("losses_cpu_quick" if args.quick else "losses_cpu")
    name += "_short" if args.short and not gpu else ""
    name += "_gpu_grid" if args.gpu_grid and not gpu else ""
    payload = {
        "benchmark": "losses",
        "device": info,
        "peaks": peaks,
        "quick": args.quick,
        "torch": torch_ok,
        "jax_auto_impl": L.auto_impl(),
        "notes": "speedup_vs[X] = median time of X / median time of JAX (> 1: JAX faster); "
        f"'jax' is total_loss with impl='auto' (= {L.auto_impl()} on this backend), "
        f"'jax_{other_impl()}' the other implementation (impl='{other_impl()}') in the same "
        "run, forward+backward rows only. "
        "fp32 rows on GPU use true fp32 matmuls in both frameworks (JAX precision HIGHEST, "
        "torch allow_tf32 False); 'tf32' rows use JAX DEFAULT precision and torch "
        "allow_tf32 True and their roofline uses the TF32 peak. torch.compile runs on a "
        "subset (compiling is slow).",
        "rows": rows,
        "errors": errors,
    }
    for name_, mode, b, m, dtype, comp in configs:
        precision = (
            "tf32" if dtype == "tf32" else ("highest" if gpu and dtype == "float32" else "default")
        )
        dt = "float32" if dtype == "tf32" else dtype
        comp = comp and torch_ok and not args.no_compile
        comp = comp and time.perf_counter() - t_start < args.budget_s
        if torch_ok and gpu:
            import torch

            torch.backends.cuda.matmul.allow_tf32 = precision == "tf32"
        ctx = (
            jax.default_matmul_precision(precision)
            if precision == "highest"
            else contextlib.nullcontext()
        )
        try:
            with ctx:
                row = bench_one(
                    name_,
                    mode,
                    b,
                    m,
                    dt,
                    device=device,
                    torch_ok=torch_ok,
                    compile_it=comp,
                    numpy_it=not gpu and dtype == "float32",
                    peaks=peaks,
                    rounds=args.rounds,
                    target_s=target_s,
                    precision=precision,
                )
        except Exception as e:  # record and go on: one failing row must not lose the others
            kind = "ASSERTION FAILED" if isinstance(e, AssertionError) else type(e).__name__
            errors.append(f"{name_} {mode} B={b} M={m} {dtype}: {kind}: {e}"[:500])
            print("ERROR", errors[-1], flush=True)
            continue
        rows.append(row)
        sp = " ".join(f"{k}={v:.2f}x" for k, v in row["speedup_vs"].items())
        print(
            f"{name_:9s} {mode:7s} B={b:5d} M={m:3d} {dtype:8s} jax "
            f"{row['impls']['jax']['median_s'] * 1e3:9.3f} ms "
            f"{row['impls']['jax']['pairs_per_s']:11.0f} pairs/s "
            f"roof {row['impls']['jax']['roofline_fraction']:.3f}  speedup {sp}",
            flush=True,
        )
        path = common.write_json(name, payload, args.out)  # after every row: partial runs count
    path = common.write_json(name, payload, args.out)
    print(f"wrote {path}", flush=True)
    if any(e.split(": ")[1] == "ASSERTION FAILED" for e in errors):
        raise SystemExit("benchmarks.losses: an assertion failed (see 'errors' in the JSON)")
    return payload


if __name__ == "__main__":
    main()
