"""PyTorch (and numpy) implementations of the alignment losses, for the benchmarks only.

The same formulas as `cia_jax.align.losses` (docs/design.md, "Alignment losses"), written
from the equations, batched over pairs: `z_i: [B, M, D]`, `z_j: [B, N, D]`, the augmented
sequences `[B, M, D]`; every function returns `[B]` per-pair losses. No masks (all frames
real). `total_loss` shares the normalisation, one similarity product and `alpha` among the
three terms, as the JAX version does, so that the benchmark compares frameworks rather than
algorithms. The numpy version is the plain, unshared forward pass (no autodiff).
"""

from __future__ import annotations

import numpy as np

try:
    import torch
except ImportError:  # the numpy peers below still work; the torch ones need torch
    torch = None

EPS = 1e-12
NEG = -1e9


def normalize(z: torch.Tensor) -> torch.Tensor:
    return z * torch.rsqrt((z * z).sum(-1, keepdim=True) + EPS)


def _tcc_from(zi_n, z_j, log_alpha, t):
    z_hat = normalize(torch.exp(log_alpha) @ z_j)  # [B, M, D]
    logits = (z_hat @ zi_n.transpose(1, 2)) / t  # [B, M, M]
    return -torch.diagonal(torch.log_softmax(logits, -1), dim1=1, dim2=2).mean(-1)


def _hic_from(s_ii, s_ij, s_ia, s_io, t):
    m, n = s_ij.shape[1], s_ij.shape[2]
    n_star = s_ij.argmax(-1, keepdim=True)  # [B, M, 1], no gradient through an index
    pos = torch.gather(s_ij, -1, n_star)[..., 0] / t
    eye = torch.eye(m, dtype=torch.bool, device=s_ij.device)
    is_pos = torch.arange(n, device=s_ij.device)[None, None, :] == n_star
    neg = torch.cat([s_ii.masked_fill(eye, NEG), s_ij.masked_fill(is_pos, NEG), s_ia, s_io], -1) / t
    return (torch.logsumexp(neg, -1) - pos).mean(-1)


def _mon_from(log_alpha):
    n = log_alpha.shape[-1]
    k = torch.arange(1, n + 1, dtype=log_alpha.dtype, device=log_alpha.device)
    mi = torch.exp(log_alpha) @ k  # [B, M]
    return torch.relu((mi[:, :-1] - mi[:, 1:]).mean(-1))


def tcc_loss(z_i, z_j, t: float = 0.1):
    zi_n, zj_n = normalize(z_i), normalize(z_j)
    log_alpha = torch.log_softmax((zi_n @ zj_n.transpose(1, 2)) / t, -1)
    return _tcc_from(zi_n, z_j, log_alpha, t)


def hic_loss(z_i, z_j, z_a, z_o, t: float = 0.1):
    zi_n = normalize(z_i)
    sim = lambda z: zi_n @ normalize(z).transpose(1, 2)
    return _hic_from(sim(z_i), sim(z_j), sim(z_a), sim(z_o), t)


def monotonic_loss(z_i, z_j, t: float = 0.1):
    zi_n, zj_n = normalize(z_i), normalize(z_j)
    return _mon_from(torch.log_softmax((zi_n @ zj_n.transpose(1, 2)) / t, -1))


def total_loss(z_i, z_j, z_a, z_o, t: float = 0.1, weights=(0.3, 0.6, 0.01)):
    """`[B]` weighted sum; one normalisation, one similarity product, one `alpha`."""
    m, n = z_i.shape[1], z_j.shape[1]
    zi_n = normalize(z_i)
    keys = normalize(torch.cat([z_i, z_j, z_a, z_o], dim=1))
    s = zi_n @ keys.transpose(1, 2)  # [B, M, M + N + 2M]
    s_ii, s_ij = s[:, :, :m], s[:, :, m : m + n]
    s_ia, s_io = s[:, :, m + n : 2 * m + n], s[:, :, 2 * m + n :]
    log_alpha = torch.log_softmax(s_ij / t, -1)
    g_tcc, g_hic, g_mon = weights
    return (
        g_tcc * _tcc_from(zi_n, z_j, log_alpha, t)
        + g_hic * _hic_from(s_ii, s_ij, s_ia, s_io, t)
        + g_mon * _mon_from(log_alpha)
    )


TORCH_LOSSES = {
    "tcc": (tcc_loss, 2),
    "hic": (hic_loss, 4),
    "monotonic": (monotonic_loss, 2),
    "total": (total_loss, 4),
}


# --- numpy (forward only) ---------------------------------------------------------------


def _np_norm(z):
    return z / np.sqrt((z * z).sum(-1, keepdims=True) + EPS)


def _np_log_softmax(x):
    mx = x.max(-1, keepdims=True)
    return x - mx - np.log(np.exp(x - mx).sum(-1, keepdims=True))


def _np_sim(a, b):
    return _np_norm(a) @ np.swapaxes(_np_norm(b), 1, 2)


def np_tcc(z_i, z_j, t=0.1):
    alpha = np.exp(_np_log_softmax(_np_sim(z_i, z_j) / t))
    z_hat = alpha @ z_j
    ls = _np_log_softmax(_np_sim(z_hat, z_i) / t)
    return -np.diagonal(ls, axis1=1, axis2=2).mean(-1)


def np_hic(z_i, z_j, z_a, z_o, t=0.1):
    s_ii, s_ij = _np_sim(z_i, z_i), _np_sim(z_i, z_j)
    m = s_ij.shape[1]
    n_star = s_ij.argmax(-1)
    pos = np.take_along_axis(s_ij, n_star[..., None], -1)[..., 0] / t
    s_ii = np.where(np.eye(m, dtype=bool), -np.inf, s_ii)
    s_ij = np.where(np.arange(s_ij.shape[2]) == n_star[..., None], -np.inf, s_ij)
    neg = np.concatenate([s_ii, s_ij, _np_sim(z_i, z_a), _np_sim(z_i, z_o)], -1) / t
    mx = neg.max(-1, keepdims=True)
    lse = mx[..., 0] + np.log(np.exp(neg - mx).sum(-1))
    return (lse - pos).mean(-1)


def np_monotonic(z_i, z_j, t=0.1):
    alpha = np.exp(_np_log_softmax(_np_sim(z_i, z_j) / t))
    mi = alpha @ np.arange(1, z_j.shape[1] + 1, dtype=z_j.dtype)
    return np.maximum((mi[:, :-1] - mi[:, 1:]).mean(-1), 0.0)


def np_total(z_i, z_j, z_a, z_o, t=0.1, weights=(0.3, 0.6, 0.01)):
    g_tcc, g_hic, g_mon = weights
    return (
        g_tcc * np_tcc(z_i, z_j, t)
        + g_hic * np_hic(z_i, z_j, z_a, z_o, t)
        + g_mon * np_monotonic(z_i, z_j, t)
    )


NUMPY_LOSSES = {
    "tcc": (np_tcc, 2),
    "hic": (np_hic, 4),
    "monotonic": (np_monotonic, 2),
    "total": (np_total, 4),
}
