"""Runs every benchmark and prints one summary: `python -m benchmarks.run [--quick] [--only ...]`.

`--quick` is the CPU smoke run (small shapes, all benchmarks, a few minutes). Without it
each benchmark runs its full grid for the device JAX sees (GPU grids when a GPU is there).
Torch comparisons are skipped, with a message, when torch is not installed. A benchmark
that fails is reported and the others still run; the exit status is 1 if any failed.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
import traceback
from pathlib import Path

BENCHMARKS = ("losses", "gemm", "train_step", "inversion", "tscem", "rollouts")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small CPU grids (a few minutes)")
    ap.add_argument("--only", nargs="*", choices=BENCHMARKS, default=None)
    ap.add_argument("--out", default=None, help="results folder (default benchmarks/results)")
    args = ap.parse_args(argv)
    import os

    import jax

    from benchmarks import common

    # Persistent XLA cache (as the tests use): MJX compiles for minutes on 2 CPU cores, so a
    # second run reuses the executables. Timed regions are checked for compilations anyway.
    cache = os.environ.get("JAX_COMPILATION_CACHE_DIR", os.path.expanduser("~/.cache/cia_jax_xla"))
    jax.config.update("jax_compilation_cache_dir", cache)

    if not common.have_torch():
        print(
            "benchmarks.run: torch is not installed (pip install -e '.[bench]'); the "
            "PyTorch comparisons are skipped",
            file=sys.stderr,
        )
    failed, times = [], {}
    t_all = time.perf_counter()
    for name in args.only or BENCHMARKS:
        if not (Path(__file__).parent / f"{name}.py").exists():
            print(f"benchmarks.run: benchmarks/{name}.py does not exist; skipped", file=sys.stderr)
            continue
        mod = importlib.import_module(f"benchmarks.{name}")
        sub = ["--quick"] if args.quick else []
        if args.out and name == "rollouts":  # the sim helper's script takes a file path
            sub += [
                "--out",
                str(Path(args.out) / f"rollouts_cpu{'_quick' if args.quick else ''}.json"),
            ]
        elif args.out:
            sub += ["--out", args.out]
        print(f"== {name} {' '.join(sub)}", flush=True)
        t0 = time.perf_counter()
        try:
            mod.main(sub)
        except (Exception, SystemExit) as e:  # one failure must not hide the others
            if isinstance(e, SystemExit) and e.code in (0, None):
                pass
            else:
                traceback.print_exc()
                failed.append(name)
        times[name] = time.perf_counter() - t0
    total = time.perf_counter() - t_all
    print(
        "== done: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in times.items())
        + f"; total {total:.0f} s"
    )
    if failed:
        print(f"benchmarks.run: FAILED: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
