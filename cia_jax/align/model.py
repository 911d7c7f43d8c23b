"""IAAformer (Sec. 3.2.1): interaction-aware alignment transformer, flax linen.

For every frame `t` the encoder reads a receptive field of `window` adjacent frames centred
on `t` (frames outside the video or on padding are masked out of every attention) and
returns the 128-d embedding `z_t` of the middle frame:

1. Action encoder (AEnc): nonlinear projection of the per-frame action priors to `C` dims,
   plus a learnable positional embedding `[window, C]`, then a transformer encoder block
   (multi-head self-attention, Eq. 3.3, and MLP) -> `z_action`.
2. Object encoder (OEnc): MLP of the object box (and, if configured, concatenated object
   appearance features) -> `z_obj` (with its own positional embedding).
3. Cross-attention (Eq. 3.5): object queries attend to action keys/values -> `z_1`
   (pre-norm residual block, so the object stream is kept beside the attended actions).
4. Temporal transformer encoder: a 1D convolution over the window, then `temporal_layers`
   ViT blocks -> `Y: [window, C]`.
5. Projection head: layer norm, then the `window` frame features are merged (flattened) and
   projected to `out_dim = 128`.

Inputs are only what both a human video and a robot execution provide (docs/design.md): wrist
position and axis-angle rotation relative to the anchor, the wrist's 2D keypoint, contact,
the object box (+ `object_feat` when `use_object_feat`); the per-frame wrist velocity is
derived from the position. Robot priors (K = 1 keypoint) and human priors (K > 1) both work.

Why linen (not nnx): the alignment stage needs a pure `embed(params, priors)` whose params
are a plain pytree (orbax checkpoints, `vmap` over videos, `jit` with a static config);
linen's `Module.apply(params, ...)` is exactly that, without nnx's split/merge at every
jit boundary.

Ablations (Table IV) are config switches: `inputs="pose"` (3D pose only, no contact or
object stream), `attention=False` (MLP action encoder and concatenation in place of self-
and cross-attention; the temporal encoder is kept).
"""

from __future__ import annotations

import dataclasses
from functools import partial

import flax.linen as nn
import jax
import jax.numpy as jnp

from cia_jax.kinematics.rotations import axis_angle_to_6d
from cia_jax.priors.format import Priors


@dataclasses.dataclass(frozen=True)
class IAAConfig:
    """Static structure of the IAAformer (hashable; pass as a static argument).

    Attributes:
      window: frames in the receptive field (odd), centred on the embedded frame.
      dim: model width `C`.
      heads: attention heads.
      temporal_layers: ViT blocks in the temporal transformer encoder.
      mlp_ratio: hidden width of the MLP blocks as a multiple of `dim`.
      out_dim: embedding size (128 in the paper).
      inputs: `"pose+obj"` (the IAAformer) or `"pose"` (Table IV "3D pose" ablation).
      attention: False for the "w/o Atten" ablation.
      use_object_feat: read `Priors.object_feat` as object appearance features.
      object_feat_dim: size F of `object_feat` when used.
      since_start: also feed the change since the first frame of the wrist position and of
        the object box (OEnc "captures changes in objects over time"; a 15-frame window
        cannot see the initial state, so the start and the end of a task, where the hand is
        at rest both times, would otherwise look alike).
      rotation: how the wrist / tcp rotation is fed: `"axis_angle"` (the priors' rotation
        vector) or `"6d"`, the first two columns of the rotation matrix (Zhou et al. 2019),
        continuous everywhere; the axis-angle sign is arbitrary at pi, where a fingers-down hand
        is. The same for human and robot videos (this function embeds both).
    """

    window: int = 9
    dim: int = 64
    heads: int = 4
    temporal_layers: int = 2
    mlp_ratio: int = 2
    out_dim: int = 128
    inputs: str = "pose+obj"
    attention: bool = True
    use_object_feat: bool = False
    object_feat_dim: int = 0
    since_start: bool = True
    rotation: str = "axis_angle"

    def __post_init__(self):
        if self.window % 2 != 1:
            raise ValueError(f"IAAConfig.window must be odd, got {self.window}")
        if self.inputs not in ("pose+obj", "pose"):
            raise ValueError(f"IAAConfig.inputs must be 'pose+obj' or 'pose', got {self.inputs!r}")

    @property
    def action_dim(self) -> int:
        rot = 3 if self.rotation == "6d" else 0  # 6 numbers instead of 3
        return (11 if self.inputs == "pose" else 12) + (3 if self.since_start else 0) + rot

    @property
    def object_dim(self) -> int:
        feat = self.object_feat_dim if self.use_object_feat else 0
        return 4 + (4 if self.since_start else 0) + feat


# Fixed input scaling so that every channel is O(1): metres, metres/frame, radians, [0, 1].
POS_SCALE, VEL_SCALE, BOX_SCALE = 4.0, 40.0, 5.0


def frame_features(priors: Priors, config: IAAConfig) -> tuple[jax.Array, jax.Array]:
    """Per-frame inputs of one unpadded or padded video.

    Returns:
      `(action [T, A], obj [T, O])`: action = wrist position (x4), wrist velocity (x40,
      zero at the first frame), rotation (`config.rotation`), wrist 2D keypoint (centred), and contact
      (unless `inputs == "pose"`), with `since_start` the wrist displacement since the first
      frame (x4); obj = box (centred), with `since_start` the box change since the first
      frame (x5), and optional appearance features.
    """
    pos = priors.wrist_pos
    vel = jnp.concatenate([jnp.zeros_like(pos[:1]), pos[1:] - pos[:-1]], axis=0)
    vel = vel * priors.mask[:, None]  # padding repeats the last frame: zero velocity
    rot = priors.wrist_rot
    if config.rotation == "6d":
        rot = axis_angle_to_6d(rot)
    parts = [POS_SCALE * pos, VEL_SCALE * vel, rot, priors.keypoints_2d[:, 0] - 0.5]
    if config.inputs != "pose":
        parts.append(priors.contact[:, None])
    if config.since_start:
        parts.append(POS_SCALE * (pos - pos[:1]))
    action = jnp.concatenate(parts, axis=-1)
    obj = [priors.object_box - 0.5]
    if config.since_start:
        obj.append(BOX_SCALE * (priors.object_box - priors.object_box[:1]))
    if config.use_object_feat:
        obj.append(priors.object_feat)
    return action, jnp.concatenate(obj, axis=-1)


def windows(x: jax.Array, mask: jax.Array, frames: jax.Array, window: int):
    """Gathers `[F, window, ...]` receptive fields centred on `frames: [F]` int.

    Returns:
      `(x_win, valid)`: `valid: [F, window]` is False outside the video or on padding.
    """
    offsets = jnp.arange(window) - window // 2
    idx = frames[:, None] + offsets[None, :]
    inside = (idx >= 0) & (idx < x.shape[0])
    idx = jnp.clip(idx, 0, x.shape[0] - 1)
    return x[idx], inside & mask[idx]


class Mlp(nn.Module):
    hidden: int
    out: int

    @nn.compact
    def __call__(self, x):
        return nn.Dense(self.out)(nn.gelu(nn.Dense(self.hidden)(x)))


class Block(nn.Module):
    """Pre-norm transformer block; `context` given -> cross-attention from `x` to it."""

    dim: int
    heads: int
    mlp_ratio: int

    @nn.compact
    def __call__(self, x, mask, context=None, context_mask=None):
        h = nn.LayerNorm()(x)
        kv = h if context is None else nn.LayerNorm()(context)
        kv_mask = mask if context is None else context_mask
        attn_mask = nn.make_attention_mask(mask, kv_mask)
        x = x + nn.MultiHeadDotProductAttention(num_heads=self.heads)(h, kv, mask=attn_mask)
        return x + Mlp(self.mlp_ratio * self.dim, self.dim)(nn.LayerNorm()(x))


class IAAformer(nn.Module):
    """Maps receptive fields `[F, window, A]`, `[F, window, O]`, `[F, window]` -> `[F, out_dim]`."""

    config: IAAConfig

    @nn.compact
    def __call__(self, action, obj, valid):
        c = self.config
        w, dim = c.window, c.dim
        pos_init = nn.initializers.normal(0.02)
        # Action encoder.
        za = Mlp(dim, dim)(action) + self.param("pos_action", pos_init, (w, dim))
        if c.attention:
            za = Block(dim, c.heads, c.mlp_ratio)(za, valid)
        else:
            za = za + Mlp(c.mlp_ratio * dim, dim)(nn.LayerNorm()(za))
        # Object encoder and cross-attention.
        if c.inputs == "pose":
            z1 = za
        else:
            zo = Mlp(dim, dim)(obj) + self.param("pos_object", pos_init, (w, dim))
            if c.attention:
                z1 = Block(dim, c.heads, c.mlp_ratio)(zo, valid, za, valid)
            else:
                z1 = nn.Dense(dim)(jnp.concatenate([za, zo], axis=-1))
                z1 = z1 + Mlp(c.mlp_ratio * dim, dim)(nn.LayerNorm()(z1))
        # Temporal transformer encoder.
        y = nn.Conv(dim, kernel_size=(3,), padding="SAME")(z1 * valid[..., None])
        for _ in range(c.temporal_layers):
            y = Block(dim, c.heads, c.mlp_ratio)(y, valid)
        # Projection head: merge the window's frame features.
        y = nn.LayerNorm()(y) * valid[..., None]
        y = y.reshape(y.shape[:-2] + (w * dim,))
        return nn.Dense(c.out_dim)(nn.gelu(nn.Dense(2 * dim)(y)))


def init_params(config: IAAConfig, key: jax.Array) -> dict:
    """Initial parameters (a plain pytree) for `config`."""
    w = config.window
    return IAAformer(config).init(
        key,
        jnp.zeros((1, w, config.action_dim)),
        jnp.zeros((1, w, config.object_dim)),
        jnp.ones((1, w), bool),
    )


def embed_frames(params: dict, priors: Priors, frames: jax.Array, config: IAAConfig) -> jax.Array:
    """Embeddings `[F, out_dim]` of the frames `frames: [F]` (int) of one video `[T, ...]`."""
    action, obj = frame_features(priors, config)
    a_win, valid = windows(action, priors.mask, frames, config.window)
    o_win, _ = windows(obj, priors.mask, frames, config.window)
    return IAAformer(config).apply(params, a_win, o_win, valid)


@partial(jax.jit, static_argnames=("config",))
def embed(params: dict, priors: Priors, config: IAAConfig = IAAConfig()) -> jax.Array:
    """Pure embedding of every frame of one video: `Priors [T, ...]` -> `[T, out_dim]`.

    Padded frames (mask False) get embeddings too, computed from their (masked) windows;
    callers pass the same mask to the losses / metrics so they never count. Batch with
    `jax.vmap(embed, in_axes=(None, 0, None))` over a `pad_batch` result.
    """
    return embed_frames(params, priors, jnp.arange(priors.length), config)
