import os

os.environ.setdefault("MPLBACKEND", "Agg")
# Offscreen MuJoCo renders (the execution videos) without a display, as experiments.run does.
os.environ.setdefault("MUJOCO_GL", "egl")
# Persistent XLA cache: MJX and the synthetic generator compile slowly on 2 CPU cores.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.expanduser("~/.cache/cia_jax_xla"))

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
