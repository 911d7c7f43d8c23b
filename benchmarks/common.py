"""Shared helpers of the benchmarks: timing, compile counting, device facts, peaks, JSON.

Timing rules (all benchmarks): every implementation is warmed up (compiled) first, then the
implementations of one configuration are timed in interleaved rounds (A, B, C, A, B, C, ...)
so that a noisy shared CPU slows them alike; each round times `inner` back-to-back calls
and the per-call median over rounds is reported. JAX results are waited for with
`block_until_ready`, CUDA torch with `torch.cuda.synchronize`.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"

# Peak numbers used for the roofline fractions (stated in every JSON result).
# H100 SXM5 datasheet (dense): FP32 67 TFLOP/s (CUDA cores), TF32 494.7, BF16 989.4 (tensor
# cores), HBM3 3.35 TB/s. H200 SXM: same compute, 4.8 TB/s.
GPU_PEAKS = {
    "H100": {"fp32": 67e12, "tf32": 494.7e12, "bf16": 989.4e12, "bytes_per_s": 3.35e12},
    "H200": {"fp32": 67e12, "tf32": 494.7e12, "bf16": 989.4e12, "bytes_per_s": 4.8e12},
}


# fp32 flop per cycle per core by the widest vector ISA in /proc/cpuinfo's flags: two FMA
# pipes of that width (2 pipes x lanes x 2 flop). AVX-512 counts 2 x 16 lanes (Intel server
# cores with two 512-bit FMA units; on one-unit or double-pumped parts the real peak is half);
# AVX2 with FMA 2 x 8 lanes (Haswell and later, AMD Zen); SSE without FMA one 4-lane add and
# one 4-lane multiply per cycle.
VECTOR_ISAS = (
    ("avx512f", 16, 64.0, "2 AVX-512 FMA units x 16 fp32 lanes x 2 flop"),
    ("avx2", 8, 32.0, "2 AVX2 FMA units x 8 fp32 lanes x 2 flop"),
    ("sse2", 4, 8.0, "one SSE add + one SSE multiply x 4 fp32 lanes"),
)


def vector_isa(flags: set[str] | frozenset[str]) -> dict:
    """The widest fp32 vector ISA among the CPU `flags` (`/proc/cpuinfo`) and its flop/cycle.

    AVX2 counts as FMA-capable only with the `fma` flag; without it, AVX2 is scored like SSE
    width x 2 (one add + one multiply of 8 lanes).

    Returns:
      `{"isa", "fp32_lanes", "flop_per_cycle", "basis"}`.
    """
    for isa, lanes, per_cycle, basis in VECTOR_ISAS:
        if isa in flags:
            if isa == "avx2" and "fma" not in flags:
                per_cycle, basis = 16.0, "AVX2 without FMA: one add + one multiply x 8 lanes"
            return {"isa": isa, "fp32_lanes": lanes, "flop_per_cycle": per_cycle, "basis": basis}
    return {"isa": "scalar", "fp32_lanes": 1, "flop_per_cycle": 2.0, "basis": "no SIMD flags"}


def cpu_flags(path: str = "/proc/cpuinfo") -> frozenset[str]:
    """The `flags` of the first processor in `path` (empty where the file is absent)."""
    with contextlib.suppress(OSError), open(path) as f:
        for line in f:
            if line.startswith("flags"):
                return frozenset(line.split(":", 1)[1].split())
    return frozenset()


def cpu_peaks() -> dict:
    """Theoretical CPU peak: cores x GHz x the flop/cycle of the detected vector ISA.

    The ISA comes from `/proc/cpuinfo`'s flags (`vector_isa`), the clock from its `cpu MHz`
    (the current clock the kernel reports, not a boost clock). CPUs have no TF32 and these
    have no bf16 FMA, so the `tf32` and `bf16` peaks equal the fp32 one. The bandwidth
    (bytes/s) is measured (a large numpy copy), since the datasheet of a shared virtual
    machine says nothing useful about it.
    """
    cores = len(os.sched_getaffinity(0))
    ghz = 2.6
    with contextlib.suppress(OSError), open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("cpu MHz"):
                ghz = float(line.split(":")[1]) / 1000.0
                break
    vec = vector_isa(cpu_flags())
    x = np.ones(32 * 2**20, np.float32)  # 128 MiB
    y = np.empty_like(x)
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        np.copyto(y, x)
        best = min(best, time.perf_counter() - t0)
    fp32 = cores * ghz * 1e9 * vec["flop_per_cycle"]
    return {
        "fp32": fp32,
        "tf32": fp32,
        "bf16": fp32,
        "bytes_per_s": 2 * x.nbytes / best,
        "vector_isa": vec,
        "note": f"{cores} cores x {ghz:.2f} GHz x {vec['flop_per_cycle']:.0f} fp32 flop/cycle "
        f"({vec['basis']}; {vec['isa']} detected in /proc/cpuinfo); tf32 and bf16 = fp32; "
        "bandwidth = measured numpy copy (read + write) of 128 MiB",
    }


# glibc `mallopt` parameters (malloc.h): M_TRIM_THRESHOLD, M_MMAP_THRESHOLD.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_ALLOCATOR: dict = {"tuned": False}


def tune_allocator(mmap_threshold: int = 1 << 30, trim_threshold: int = (1 << 31) - 1) -> dict:
    """Keeps large freed blocks in the process heap (glibc), for every framework in the process.

    XLA's CPU runtime allocates the temporaries of each call afresh (tens of MiB for the loss
    at B = 64); glibc serves blocks above its mmap threshold (at most 32 MiB) with `mmap` and
    unmaps them on free, so every call faults its temporaries back in page by page. Raising
    the mmap and trim thresholds makes glibc reuse the memory: on the 2-core CI machine the
    B = 64 `total_loss` step goes from ~40 ms to ~25 ms, and PyTorch's from ~43 to ~30 ms
    (`benchmarks/README.md`). The same as `MALLOC_MMAP_THRESHOLD_` / `MALLOC_TRIM_THRESHOLD_`
    in the environment, but settable after start-up. Applied once per process; on another
    C library it does nothing and says so in the returned record (stored in the JSON).
    """
    if _ALLOCATOR["tuned"]:
        return dict(_ALLOCATOR)
    import ctypes
    import ctypes.util

    rec = {"tuned": False, "mmap_threshold": mmap_threshold, "trim_threshold": trim_threshold}
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        ok = libc.mallopt(_M_MMAP_THRESHOLD, mmap_threshold) == 1
        ok = ok and libc.mallopt(_M_TRIM_THRESHOLD, trim_threshold) == 1
        rec["tuned"] = bool(ok)
        rec["note"] = "glibc mallopt" if ok else "mallopt refused the values"
    except (OSError, AttributeError) as e:  # not glibc (musl, macOS): leave the allocator be
        rec["note"] = f"allocator not tuned: {e}"
    _ALLOCATOR.clear()
    _ALLOCATOR.update(rec)
    return dict(rec)


def device_info() -> dict:
    """Device and software versions for the JSON results."""
    dev = jax.devices()[0]
    info = {
        "platform": dev.platform,
        "device_kind": dev.device_kind,
        "device_count": jax.device_count(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_cores": len(os.sched_getaffinity(0)),
        "python": sys.version.split()[0],
        "jax": jax.__version__,
        "numpy": np.__version__,
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "allocator": dict(_ALLOCATOR),
        "cpu_vector_isa": vector_isa(cpu_flags())["isa"],
    }
    # "AMD EPYC" names several CPU kinds (an AVX2 and an AVX-512 one were lent): the family
    # and model tell them apart.
    first: dict[str, str] = {}
    with contextlib.suppress(OSError), open("/proc/cpuinfo") as f:
        for line in f:
            if not line.strip():  # the end of the first processor's block
                break
            key, _, value = line.partition(":")
            first.setdefault(key.strip(), value.strip())
    for key, name in (("model name", "cpu"), ("cpu family", "cpu_family"), ("model", "cpu_model")):
        if key in first:
            info[name] = first[key]
    # Settings that change what the kernels run (ISA caps, thread counts), where set.
    prefixes = ("XLA_FLAGS", "ATEN_CPU_CAPABILITY", "ONEDNN_", "OPENBLAS_", "OMP_", "MKL_")
    info["env"] = {k: v for k, v in sorted(os.environ.items()) if k.startswith(prefixes)}
    try:
        import torch

        info["torch"] = torch.__version__
        info["torch_threads"] = torch.get_num_threads()
        if torch.cuda.is_available():
            info["torch_cuda_device"] = torch.cuda.get_device_name(0)
    except ImportError:
        info["torch"] = None
    return info


def gpu_peaks(device_kind: str) -> dict:
    """Peaks of the GPU named `device_kind` (H100 or H200), or H100's when unknown."""
    for name, peaks in GPU_PEAKS.items():
        if name in device_kind:
            return {**peaks, "note": f"{name} SXM datasheet (dense)"}
    return {**GPU_PEAKS["H100"], "note": f"unknown GPU {device_kind!r}: H100 SXM datasheet"}


class CompileCounter:
    """Counts XLA backend compilations (a `jax.monitoring` listener) while active.

    Use `with CompileCounter() as cc: ...; assert cc.count == 0`.
    """

    _EVENT = "/jax/core/compile/backend_compile_duration"
    _active: list[CompileCounter] = []
    _installed = False

    def __init__(self):
        self.count = 0

    @classmethod
    def _listener(cls, event: str, duration: float, **kwargs) -> None:
        if event == cls._EVENT:
            for c in cls._active:
                c.count += 1

    def __enter__(self) -> CompileCounter:
        if not CompileCounter._installed:
            jax.monitoring.register_event_duration_secs_listener(CompileCounter._listener)
            CompileCounter._installed = True
        CompileCounter._active.append(self)
        return self

    def __exit__(self, *exc) -> None:
        CompileCounter._active.remove(self)


def block(x):
    """Waits for a pytree of JAX arrays (or torch tensors) to be computed."""
    leaves = jax.tree.leaves(x)
    for leaf in leaves:
        if hasattr(leaf, "block_until_ready"):
            leaf.block_until_ready()
    return x


def timed(fn: Callable[[], object], sync: Callable[[object], object]) -> float:
    """Seconds of one call of `fn` followed by `sync` of its result."""
    t0 = time.perf_counter()
    sync(fn())
    return time.perf_counter() - t0


def calibrate(fn, sync, target_s: float, max_inner: int = 1000) -> int:
    """Calls per round so that one round takes about `target_s` seconds."""
    dt = max(timed(fn, sync), 1e-6)
    return int(max(1, min(max_inner, target_s / dt)))


def interleaved(
    impls: dict[str, tuple[Callable[[], object], Callable[[object], object]]],
    rounds: int = 7,
    target_s: float = 0.05,
) -> dict[str, dict]:
    """Times already-warm `impls` `{name: (fn, sync)}` in interleaved rounds.

    Returns:
      `{name: {"median_s", "min_s", "rounds", "inner"}}` per call.
    """
    inner = {k: calibrate(fn, sync, target_s) for k, (fn, sync) in impls.items()}
    samples = {k: [] for k in impls}
    for _ in range(rounds):
        for k, (fn, sync) in impls.items():
            t0 = time.perf_counter()
            out = None
            for _ in range(inner[k]):
                out = fn()
            sync(out)
            samples[k].append((time.perf_counter() - t0) / inner[k])
    return {
        k: {
            "median_s": statistics.median(v),
            "min_s": min(v),
            "rounds": rounds,
            "inner": inner[k],
        }
        for k, v in samples.items()
    }


def write_json(name: str, payload: dict, out_dir: str | Path | None = None) -> Path:
    """Writes `payload` to `<out_dir or benchmarks/results>/<name>.json`; returns the path."""
    out = Path(out_dir) if out_dir else RESULTS
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.json"
    path.write_text(json.dumps(payload, indent=1, default=float) + "\n")
    return path


def have_torch() -> bool:
    try:
        import torch  # noqa: F401
    except ImportError:
        return False
    return True


def random_priors(n: int, t: int, seed: int = 0, k: int = 21):
    """A padded `Priors [n, t, ...]` batch of smooth random human-like priors (timing data).

    Wrist positions are random walks of about 1 cm per frame around the pelvis anchor
    (metres), rotations small axis-angles, keypoints and boxes in [0, 1]; lengths are drawn
    in `[t // 2, t]` and the rest is padding (mask False), as `pad_batch` would give.
    Only shapes matter for timing; no benchmark reads these as a task.
    """
    from cia_jax.priors.format import Priors

    rng = np.random.default_rng(seed)
    walk = lambda *s: np.cumsum(rng.normal(0.0, 0.01, (n, t) + s), axis=1).astype(np.float32)
    lengths = rng.integers(t // 2, t + 1, n)
    mask = np.arange(t)[None, :] < lengths[:, None]
    box_lo = rng.uniform(0.2, 0.5, (n, t, 2)).astype(np.float32)
    return Priors(
        wrist_pos=np.array([0.3, -0.2, 0.0], np.float32) + walk(3),
        wrist_rot=0.5 + walk(3),
        keypoints_2d=np.clip(0.5 + walk(k, 2), 0.0, 1.0),
        contact=(rng.uniform(size=(n, t)) > 0.5).astype(np.float32),
        object_box=np.concatenate([box_lo, box_lo + 0.2], axis=-1),
        mask=mask,
        body_pose=0.1 * walk(21, 3),
        global_orient=0.1 * walk(3),
        phase=np.where(mask, 0, -1).astype(np.int32),
    )
