"""Benchmark of one IAAformer training step (`cia_jax.align.train.train_step`), pairs/s.

One step samples `pairs` video pairs and `frames` frames of each, builds the hindsight-
augmented copies, embeds four sequences per pair, evaluates `total_loss` and takes one AdamW
step; it is jitted once with the config static and called with fresh keys (asserted: no
compilation while timing). FLOPs and bytes come from XLA's own cost analysis of the
compiled step; the roofline fraction uses the peaks in the JSON.

    python -m benchmarks.train_step [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax

from benchmarks import common
from cia_jax.align import train as T


def cost(compiled) -> tuple[float, float]:
    """`(flops, bytes accessed)` of a compiled XLA executable (0 where XLA gives none)."""
    ca = compiled.cost_analysis()
    if isinstance(ca, list):
        ca = ca[0] if ca else {}
    ca = ca or {}
    return float(ca.get("flops", 0.0)), float(ca.get("bytes accessed", 0.0))


def bench_pairs(pairs: int, data, peaks: dict, rounds: int, target_s: float, model=None) -> dict:
    cfg = T.get_config(pairs=pairs)
    if model is not None:
        cfg = dataclasses.replace(cfg, model=model)
    state = T.init_state(cfg, jax.random.key(0))
    step = jax.jit(lambda s, d, k: T.train_step(s, d, k, cfg))
    keys = jax.random.split(jax.random.key(1), 64)
    t0 = time.perf_counter()
    compiled = step.lower(state, data, keys[0]).compile()
    compile_s = time.perf_counter() - t0
    flops, nbytes = cost(compiled)
    common.block(step(state, data, keys[0]))
    it = iter(range(10**9))
    fn = lambda: step(state, data, keys[next(it) % 64])
    with common.CompileCounter() as cc:
        times = common.interleaved({"jax": (fn, common.block)}, rounds=rounds, target_s=target_s)
    assert cc.count == 0, f"train_step pairs={pairs}: {cc.count} compilations while timing"
    t = times["jax"]["median_s"]
    roof = max(flops / peaks["fp32"], nbytes / peaks["bytes_per_s"])
    flop_frac = flops / peaks["fp32"] / t
    return {
        "pairs": pairs,
        "frames": cfg.frames,
        "videos": int(data.mask.shape[0]),
        "T": int(data.mask.shape[1]),
        "model": dataclasses.asdict(cfg.model),
        "compile_s": compile_s,
        "xla_flops": flops,
        "xla_bytes": nbytes,
        **times["jax"],
        "pairs_per_s": pairs / t,
        "roofline_fraction": roof / t if roof > 0 else None,
        "flop_fraction": flop_frac,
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
    peaks = common.gpu_peaks(info["device_kind"]) if gpu else common.cpu_peaks()
    data = jax.tree.map(jax.numpy.asarray, common.random_priors(12 if args.quick else 24, 120))
    if gpu:
        sizes = (64, 256, 1024)
    else:
        sizes = (4,) if args.quick else (8, 32)
    rows = []
    payload = {
        "benchmark": "train_step",
        "device": info,
        "peaks": peaks,
        "quick": args.quick,
        "notes": "JAX only: no PyTorch IAAformer exists to compare with. FLOPs/bytes from "
        "XLA cost_analysis of the compiled step (its bytes count every fused op's operands, "
        "an upper bound on traffic); roofline_fraction = max(flops/peak, bytes/bw)/time, "
        "flop_fraction = flops/peak/time. quick: the quick model config (window 7, dim 32).",
        "rows": rows,
    }
    name = "train_step_gpu" if gpu else ("train_step_cpu_quick" if args.quick else "train_step_cpu")
    for p in sizes:
        model = T.get_config(quick=True).model if args.quick else None
        row = bench_pairs(p, data, peaks, rounds=3 if args.quick else 5, target_s=0.2, model=model)
        rows.append(row)
        common.write_json(name, payload, args.out)  # after every row
        print(
            f"train_step pairs={p:5d} {row['median_s'] * 1e3:9.2f} ms "
            f"{row['pairs_per_s']:9.1f} pairs/s compile {row['compile_s']:.1f} s "
            f"roof {row['roofline_fraction'] or 0:.4f}",
            flush=True,
        )
    print(f"wrote {common.write_json(name, payload, args.out)}", flush=True)
    return payload


if __name__ == "__main__":
    main()
