"""TS-CEM, the alignment reward and the host loop (Adapt)."""
