"""Shared setup of the simulator tests: a persistent JAX compilation cache (MJX compiles slowly
on the CPU; the cache makes every run after the first cheap)."""

import os

import jax

jax.config.update(
    "jax_compilation_cache_dir",
    os.environ.get("CIA_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "cia_jax_xla")),
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
