"""TrajGAN networks (Sec. 3.4): generator G, trajectory discriminator D, contact discriminator D_c.

Generator `G(v)`, `v [8]` Gaussian noise -> `[steps, 7]` trajectory:
  1. `G_fc`: four fully connected layers `fc0..fc3` (leaky ReLU after the first three); `fc3`
     emits `tokens * d_model` features, reshaped to `tokens` time tokens.
  2. learned positional embedding, `layers` pre-LayerNorm transformer blocks (self-attention
     over the time tokens + MLP), LayerNorm, a Dense head to 7 channels per token.
  3. linear interpolation from the `tokens` anchor times to `steps` time steps (a fixed
     `[steps, tokens]` matrix; identity when `tokens == steps`), which keeps trajectories smooth
     and the transformer cheap (GAN inversion runs it thousands of times).
  Channels 0..5 are normalised position / axis-angle (see `data.Normalizer`); channel 6 is the
  gripper logit, turned into a state in [0, 1] by a sigmoid (`gripper_sigmoid`).

Discriminator `D`: a fixed temporal low-pass, then an MLP on the flattened trajectory and its velocities, with a
minibatch-stddev feature (against mode collapse), one logit per trajectory.

Contact discriminator `D_c`: an MLP on the normalised contact point `[3]`, one logit.
"""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

LATENT_DIM = 8


@dataclasses.dataclass(frozen=True)
class TrajGANConfig:
    """Static TrajGAN configuration (architecture and training); hashable, so jit-static.

    Attributes:
      steps: time steps of a trajectory.
      latent_dim: size of the Gaussian noise `v` (8 in the paper).
      fc_widths: widths of the first three fully connected layers of `G_fc`.
      tokens: time tokens of the generator transformer (anchor times, interpolated to `steps`).
      d_model, heads, layers, mlp_dim: generator transformer sizes.
      d_widths: widths of the hidden Dense layers of D.
      d_hidden: width of the Dense layers of D and D_c.
      batch_size: trajectories per step.
      num_steps: training steps; chunk: steps per compiled `lax.scan` chunk (log interval).
      lr_g, lr_d: Adam learning rates (b1 = 0.5, b2 = 0.99).
      r1_gamma: R1 penalty weight on real trajectories for D (`gamma / 2 * |grad D(real)|^2`).
      r1_gamma_c: R1 penalty weight on real contact points for D_c (weaker: the contact
        distributions differ by small shifts of a 3-d point, which a strongly smoothed D_c misses).
      contact_weight: weight of the D_c term in the generator loss.
      ema_decay: per-step decay of the moving average of G's weights (the returned generator).
      checkpoint_every: chunks between orbax checkpoints when a workdir is given.
    """

    steps: int = 64
    latent_dim: int = LATENT_DIM
    fc_widths: tuple[int, ...] = (64, 128, 128)
    tokens: int = 16
    d_model: int = 32
    heads: int = 2
    layers: int = 2
    mlp_dim: int = 64
    d_widths: tuple[int, ...] = (256, 128)
    d_hidden: int = 64
    batch_size: int = 64
    num_steps: int = 4000
    chunk: int = 200
    lr_g: float = 1e-3
    lr_d: float = 1e-3
    r1_gamma: float = 1.0
    r1_gamma_c: float = 0.05
    contact_weight: float = 1.0
    ema_decay: float = 0.995
    checkpoint_every: int = 5

    @classmethod
    def quick(cls, **overrides) -> TrajGANConfig:
        """A configuration that trains in well under a minute of CPU (tests, smoke runs)."""
        base = dict(num_steps=1200, chunk=200, fc_widths=(32, 64, 64), d_model=24, mlp_dim=48)
        return cls(**{**base, **overrides})


def interpolation_matrix(steps: int, tokens: int) -> np.ndarray:
    """`[steps, tokens]` linear interpolation from `tokens` evenly spaced anchors to `steps` samples."""
    s = np.linspace(0.0, tokens - 1.0, steps)
    i0 = np.clip(np.floor(s).astype(int), 0, max(tokens - 2, 0))
    frac = s - i0
    m = np.zeros((steps, tokens), np.float32)
    m[np.arange(steps), i0] += 1.0 - frac
    m[np.arange(steps), np.minimum(i0 + 1, tokens - 1)] += frac
    return m


class Block(nn.Module):
    """Pre-LayerNorm transformer block over `[..., tokens, d_model]`."""

    heads: int
    mlp_dim: int

    @nn.compact
    def __call__(self, h: jax.Array) -> jax.Array:
        d = h.shape[-1]
        a = nn.LayerNorm()(h)
        h = h + nn.MultiHeadDotProductAttention(num_heads=self.heads, qkv_features=d)(a, a)
        m = nn.LayerNorm()(h)
        m = nn.Dense(d)(nn.gelu(nn.Dense(self.mlp_dim)(m)))
        return h + m


class Generator(nn.Module):
    """`v [..., 8] -> [..., steps, 7]`: normalised position/rotation and gripper logit."""

    config: TrajGANConfig

    @nn.compact
    def __call__(self, v: jax.Array) -> jax.Array:
        c = self.config
        h = v
        for i, width in enumerate(c.fc_widths):
            h = nn.leaky_relu(nn.Dense(width, name=f"fc{i}")(h), 0.2)
        h = nn.Dense(c.tokens * c.d_model, name=f"fc{len(c.fc_widths)}")(h)
        h = h.reshape(h.shape[:-1] + (c.tokens, c.d_model))
        pos = self.param("pos_embed", nn.initializers.normal(0.02), (c.tokens, c.d_model))
        h = h + pos
        for i in range(c.layers):
            h = Block(c.heads, c.mlp_dim, name=f"block{i}")(h)
        out = nn.Dense(7, name="head")(nn.LayerNorm()(h))  # [..., tokens, 7]
        if c.tokens == c.steps:
            return out
        interp = jnp.asarray(interpolation_matrix(c.steps, c.tokens))
        return jnp.einsum("st,...tc->...sc", interp, out)


def gripper_sigmoid(x: jax.Array) -> jax.Array:
    """Generator output `[..., steps, 7]` with the gripper logit (channel 6) mapped through a sigmoid."""
    return x.at[..., 6].set(jax.nn.sigmoid(x[..., 6]))


def minibatch_std(x: jax.Array) -> jax.Array:
    """Appends one feature: the mean over features of the across-batch std of `x [B, ..., C]`."""
    s = jnp.sqrt(jnp.var(x, axis=0) + 1e-8).mean()
    return jnp.concatenate([x, jnp.broadcast_to(s, x.shape[:-1] + (1,))], axis=-1)


def lowpass(x: jax.Array, width: int) -> jax.Array:
    """Triangular moving average of `x [B, steps, C]` along time (`2 * width - 1` taps, edge-padded)."""
    if width <= 1:
        return x
    taps = np.concatenate([np.arange(1, width + 1), np.arange(width - 1, 0, -1)]).astype(np.float32)
    taps = jnp.asarray(taps / taps.sum())
    xp = jnp.pad(x, ((0, 0), (width - 1, width - 1), (0, 0)), mode="edge")
    n = x.shape[1]
    return sum(taps[i] * xp[:, i : i + n] for i in range(taps.shape[0]))


class Discriminator(nn.Module):
    """`[B, steps, 7]` normalised trajectories -> `[B]` real/fake logits.

    D first low-passes its input at the generator's temporal resolution (a triangular moving
    average over `steps / tokens` steps): extraction jitter, which an 8-d latent cannot
    reproduce (and a robot should not execute), is not a cue for either player. Then an MLP
    on the flattened trajectory and its per-step differences (velocities), with a
    minibatch-stddev feature before the last layer. An MLP rather than strided convolutions:
    the R1 penalty differentiates D twice, and the double backward pass of a convolution is
    about ten times slower on the CPU than that of a Dense layer of the same size.
    """

    config: TrajGANConfig

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        c = self.config
        x = lowpass(x, max(c.steps // c.tokens, 1))
        vel = jnp.diff(x, axis=1) * (x.shape[1] / 8.0)
        h = jnp.concatenate([x.reshape(x.shape[0], -1), vel.reshape(x.shape[0], -1)], axis=-1)
        for width in c.d_widths:
            h = nn.leaky_relu(nn.Dense(width)(h), 0.2)
        h = minibatch_std(h)
        return nn.Dense(1)(h)[:, 0]


class ContactDiscriminator(nn.Module):
    """`[B, 3]` normalised contact points -> `[B]` real/fake logits."""

    config: TrajGANConfig

    @nn.compact
    def __call__(self, p: jax.Array) -> jax.Array:
        h = p
        for _ in range(2):
            h = nn.leaky_relu(nn.Dense(self.config.d_hidden)(h), 0.2)
        return nn.Dense(1)(h)[:, 0]
