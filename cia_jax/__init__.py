"""cia-jax: Contrast-Imitate-Adapt (CIA) in JAX. See README.md and docs/design.md."""

__version__ = "0.1.0"
