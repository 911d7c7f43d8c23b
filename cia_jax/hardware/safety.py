"""Pre-motion safety checks shared by every adapter (docs/hardware.md, "Safety checks").

A trajectory `[steps, 7]` is in the anchor frame (robot origin: x forward, y left, z up): tcp
position (metres), tcp rotation as axis-angle (radians), gripper command in [0, 1]; frames are
`dt` seconds apart. Before anything moves, `check_trajectory` verifies, in order:

1. shape `[steps >= 2, 7]` and finite values;
2. tcp inside the workspace box (default: the registered tasks' layouts and motions,
   `cia_jax.tasks`, with a margin);
3. gripper within [0, 1];
4. success confidence (Eq. confidence) at or above the threshold (0.99), when given;
5. IK feasibility within joint limits: the project's damped least squares
   (`cia_jax.kinematics.ik`, unweighted, steps of at most 0.3 rad) on the RM65 tcp, position
   and orientation, warm-started frame to frame from the trajectory's start joints (the
   plan's carried start, `resolve_start`, or its start branch); residual below 5 mm and 3 deg
   at every frame;
6. joint speed `|dq| / dt` within the vendor maxima `rm65.JOINT_SPEED_MAX`;
7. frame-to-frame joint change within `rm65.PASS_THROUGH_MAX_STEP` (10 deg), beyond which the
   controller's pass-through mode does not respond.

The joint trajectory it returns is what a joint-space adapter would stream. The IK core is a
jitted pure function, vmappable over trajectories (`trajectory_ik_batch`), so every elite of a
TS-CEM iteration can be checked in one call.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.hardware.base import SafetyReport
from cia_jax.kinematics import ik, rm65
from cia_jax.kinematics.rotations import axis_angle_to_matrix
from cia_jax.sim import control, rollout
from cia_jax.tasks import TASKS

DEG = np.pi / 180.0
# Start joints (radians): the IK solution for the pose where the synthetic human demonstrations
# start, tcp at about (0.205, -0.277, 0.05) m with rotation vector (-1.24, 1.25, -1.20).
DEFAULT_START_Q = (-1.705, -0.683, -1.791, -1.634, 1.635, 0.661)


def default_workspace(margin: float = 0.10) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Axis-aligned tcp box `(low [3], high [3])` in the anchor frame, metres.

    The union over the registered tasks of where the hand must go (`Task.workspace`: contact
    targets, the grasp lift, drawer travel in both directions, the fridge handle's arc about
    its hinge, the wiping stroke), grown by `margin` on every side.
    """
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)

    def add(x, y, z):
        for axis, rng in enumerate((x, y, z)):
            lo[axis] = min(lo[axis], rng[0])
            hi[axis] = max(hi[axis], rng[1])

    for task in TASKS.values():
        add(*task.workspace())
    return tuple(float(v) for v in lo - margin), tuple(float(v) for v in hi + margin)


@dataclasses.dataclass(frozen=True)
class SafetyConfig:
    """Limits for `check_trajectory` (frozen, hashable; every field has a unit).

    Attributes:
      dt: seconds between trajectory frames (the adapter's streaming period).
      workspace_low, workspace_high: tcp box in the anchor frame, metres.
      start_q: `[6]` joints (radians) the IK warm-starts from: the adapters set the
        trajectory's start (`resolve_start`).
      pos_tol: IK position residual bound, metres (5 mm).
      rot_tol: IK orientation residual bound, radians (3 deg).
      joint_limit: `[6]` symmetric joint limits, radians.
      joint_speed_max: `[6]` joint speed limits, rad/s.
      max_step: largest joint change between frames, radians (pass-through limit, 10 deg).
      min_confidence: success-confidence threshold (Eq. confidence), checked when given.
      ik_iters_first: DLS iterations for frame 0 (from `start_q`, possibly far away).
      ik_iters: DLS iterations per later frame (warm-started from the previous frame).
      damping: DLS damping lambda (rad-metre units, squared in the normal equations).
    """

    dt: float = 0.02
    workspace_low: tuple[float, ...] = dataclasses.field(
        default_factory=lambda: default_workspace()[0]
    )
    workspace_high: tuple[float, ...] = dataclasses.field(
        default_factory=lambda: default_workspace()[1]
    )
    start_q: tuple[float, ...] = DEFAULT_START_Q
    pos_tol: float = 0.005
    rot_tol: float = 3.0 * DEG
    joint_limit: tuple[float, ...] = tuple(float(v) for v in rm65.JOINT_LIMIT)
    joint_speed_max: tuple[float, ...] = tuple(float(v) for v in rm65.JOINT_SPEED_MAX)
    max_step: float = float(rm65.PASS_THROUGH_MAX_STEP)
    min_confidence: float = 0.99
    ik_iters_first: int = 150
    ik_iters: int = 12
    damping: float = 0.03


# --- IK core (pure JAX) ------------------------------------------------------------------------


# The safety checks' `ik.dls_step` parameters besides `limit` and `damping` (from the config):
# no rotation weighting, at most 0.3 rad of joint change per iteration, the arccos log map.
DLS_PARAMS = {"rot_weight": 1.0, "max_step": 0.3, "rot_log": "acos"}


def _trajectory_ik(pos, rotvec, q0, limit, iters_first, iters, damping):
    rot = jax.vmap(axis_angle_to_matrix)(rotvec)
    return ik.dls_solve_path(
        pos, rot, q0, iters_first, iters, limit=limit, damping=damping, **DLS_PARAMS
    )


trajectory_ik = jax.jit(_trajectory_ik, static_argnames=("iters_first", "iters"))
trajectory_ik.__doc__ = """The safety checks' IK of a tcp trajectory (`ik.dls_solve_path`, the
project's one DLS, with `DLS_PARAMS`), warm-started frame to frame.

Args:
  pos: `[T, 3]` tcp positions, anchor frame, metres.
  rotvec: `[T, 3]` tcp rotations, axis-angle, anchor frame.
  q0: `[6]` start joints (radians).
  limit: `[6]` symmetric joint limits (radians); iterates are projected onto them.
  iters_first, iters: DLS iterations for frame 0 and for each later frame (static).
  damping: DLS damping.

Returns:
  `(q [T, 6] radians, pos_err [T] metres, rot_err [T] radians)`.
"""
# `trajectory_ik` vmapped over trajectories: `pos [B, T, 3], rotvec [B, T, 3]`, shared `q0`.
trajectory_ik_batch = jax.jit(
    jax.vmap(_trajectory_ik, in_axes=(0, 0, None, None, None, None, None)),
    static_argnums=(4, 5),
)


# --- the checks (numpy at the edge) ------------------------------------------------------------


def well_formed(traj: np.ndarray) -> bool:
    """True for a finite `[steps >= 2, 7]` array: what check 1 of `check_trajectory` asks
    before any IK can run (the checks themselves name what is wrong otherwise)."""
    return (
        traj.ndim == 2
        and traj.shape[1] == 7
        and traj.shape[0] >= 2
        and bool(np.all(np.isfinite(traj)))
    )


@functools.partial(jax.jit, static_argnames="dt")
def _start_branch(traj: jax.Array, dt: float, first: jax.Array | None) -> jax.Array:
    seeds = rollout.ik_seeds()
    if first is not None:
        seeds = jnp.concatenate([first[None], seeds])
    return control.start_joints(traj, seeds, dt)


def start_branch(traj, dt: float, current=None) -> np.ndarray:
    """`[6]` joints (radians) an adapter starts `traj [steps, 7]` (rows `dt` s apart) from when
    no start comes with it: the IK branch of frame 0 from which the controller follows the
    trajectory best (`cia_jax.sim.control.start_joints` over the rollouts' fixed seeds, ties
    to the first seed in their fixed order). A real arm passes its `current [6]` joints, which
    then come first in that order: among equally good branches it stays on the one it stands
    on instead of swinging to a twin (an order, not a distance, so rounding cannot flip it)."""
    first = None if current is None else jnp.asarray(current, jnp.float32)
    return np.asarray(_start_branch(jnp.asarray(traj, jnp.float32), float(dt), first))


_start_mismatch = jax.jit(control.start_mismatch)  # eagerly: ~40 ms of op-by-op dispatch

# A carried start must be an IK solution of frame 0 to this tolerance (metres, radians): the
# planner's start is exact to float32 (~1e-6), so anything looser is another trajectory's.
START_POS_TOL = 1e-3
START_ROT_TOL = 0.01


def resolve_start(traj, dt: float, start_q=None, current=None) -> tuple[np.ndarray, str | None]:
    """`(start joints [6], reason)` for a well-formed `traj [steps, 7]`.

    With `start_q` (the joints the plan was built from, `adapt.feasible.feasible_plan_and_start`)
    the start is those joints, after checking that they are finite, inside the joint limits
    and an IK solution of `traj[0]` (`START_POS_TOL`, `START_ROT_TOL`); `reason` names the
    first check that fails (None when all pass). Without it, `start_branch(traj, dt, current)`.
    """
    if start_q is None:
        return start_branch(traj, dt, current), None
    q = np.asarray(start_q, np.float64)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        return np.zeros(6), f"start_q must be 6 finite joint angles, got shape {list(q.shape)}"
    over = np.abs(q) > np.asarray(rm65.JOINT_LIMIT)
    if over.any():
        j = int(np.argmax(over))
        return q, (
            f"start_q joint {j + 1} = {q[j] / DEG:.1f} deg outside the limit "
            f"{rm65.JOINT_LIMIT[j] / DEG:.0f} deg"
        )
    pe, re = (float(x) for x in _start_mismatch(jnp.asarray(q), jnp.asarray(traj[0])))
    if pe > START_POS_TOL or re > START_ROT_TOL:
        return q, (
            f"start_q is not an IK solution of frame 0: {pe * 1e3:.1f} mm, {re / DEG:.2f} deg off "
            f"(tolerance {START_POS_TOL * 1e3:.0f} mm, {START_ROT_TOL / DEG:.2f} deg)"
        )
    return q, None


def check_trajectory(
    traj, config: SafetyConfig | None = None, confidence: float | None = None
) -> SafetyReport:
    """Runs every check on one trajectory; moves nothing.

    Args:
      traj: `[steps, 7]` anchor-frame trajectory (tcp pos metres, axis-angle, gripper [0, 1]).
      config: limits (default `SafetyConfig()`).
      confidence: success confidence of the trajectory (Eq. confidence); None skips check 4.

    Returns:
      `SafetyReport(ok, reasons, joints [steps, 6], info)`.
    """
    cfg = config or SafetyConfig()
    traj = np.asarray(traj, np.float64)
    if traj.ndim != 2 or traj.shape[1] != 7 or traj.shape[0] < 2:
        return SafetyReport(
            False, [f"shape {list(traj.shape)}, expected [steps >= 2, 7]"], np.zeros((0, 6))
        )
    steps = traj.shape[0]
    if not np.all(np.isfinite(traj)):
        bad = int(np.argmax(~np.isfinite(traj).all(axis=1)))
        return SafetyReport(
            False, [f"non-finite value (NaN or inf) at frame {bad}"], np.zeros((steps, 6))
        )
    reasons: list[str] = []
    pos, rotvec, grip = traj[:, :3], traj[:, 3:6], traj[:, 6]
    low, high = np.asarray(cfg.workspace_low), np.asarray(cfg.workspace_high)
    outside = (pos < low) | (pos > high)
    if outside.any():
        f, a = np.argwhere(outside)[0]
        reasons.append(
            f"tcp leaves the workspace at frame {f}: {'xyz'[a]} = {pos[f, a]:.3f} m outside "
            f"[{low[a]:.3f}, {high[a]:.3f}]"
        )
    if np.any((grip < 0.0) | (grip > 1.0)):
        f = int(np.argmax((grip < 0.0) | (grip > 1.0)))
        reasons.append(f"gripper command {grip[f]:.3f} outside [0, 1] at frame {f}")
    if confidence is not None and not confidence >= cfg.min_confidence:
        reasons.append(f"success confidence {confidence:.4f} below {cfg.min_confidence}")

    limit = np.asarray(cfg.joint_limit)
    q, pe, re = trajectory_ik(
        jnp.asarray(pos, jnp.float32),
        jnp.asarray(rotvec, jnp.float32),
        jnp.asarray(cfg.start_q, jnp.float32),
        jnp.asarray(limit, jnp.float32),
        cfg.ik_iters_first,
        cfg.ik_iters,
        jnp.float32(cfg.damping),
    )
    q, pe, re = np.asarray(q, np.float64), np.asarray(pe), np.asarray(re)
    infeasible = (pe > cfg.pos_tol) | (re > cfg.rot_tol)
    if infeasible.any():
        f = int(np.argmax(infeasible))
        reasons.append(
            f"IK infeasible within joint limits at frame {f}: residual {pe[f] * 1e3:.1f} mm, "
            f"{re[f] / DEG:.1f} deg (bounds {cfg.pos_tol * 1e3:.0f} mm, "
            f"{cfg.rot_tol / DEG:.0f} deg)"
        )
    dq = np.abs(np.diff(q, axis=0))
    speed = dq / cfg.dt
    ratio = speed / np.asarray(cfg.joint_speed_max)
    if np.any(ratio > 1.0):
        f, j = np.unravel_index(np.argmax(ratio), ratio.shape)
        reasons.append(
            f"joint {j + 1} speed {speed[f, j] / DEG:.0f} deg/s over the limit "
            f"{cfg.joint_speed_max[j] / DEG:.0f} deg/s between frames {f} and {f + 1}"
        )
    if np.any(dq > cfg.max_step):
        f, j = np.unravel_index(np.argmax(dq), dq.shape)
        reasons.append(
            f"joint {j + 1} jumps {dq[f, j] / DEG:.1f} deg between frames {f} and {f + 1} "
            f"(pass-through limit {cfg.max_step / DEG:.0f} deg)"
        )
    info = {
        "ik_pos_err_max_m": float(pe.max()),
        "ik_rot_err_max_rad": float(re.max()),
        "joint_step_max_rad": float(dq.max()),
        "joint_speed_ratio_max": float(ratio.max()),
    }
    return SafetyReport(not reasons, reasons, q, info)
