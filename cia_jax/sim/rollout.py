"""Batched rollouts of Cartesian trajectories in MJX, robot-side priors, and the MuJoCo C twin.

`make_rollout(task, steps, substeps)` returns a cached jitted `fn(layout, traj) -> RolloutResult`
(and `make_batched_rollout` its `vmap` over both arguments): the layout is written into the
model, the arm starts at the IK solution of `traj[0]`, then `lax.scan` over the `steps` rows
runs one differential-IK control period per row (`control.ik_step`) and `substeps` physics
steps inside it (arm joint targets interpolated linearly, hand targets from the gripper
command). After every row it records the robot priors (tcp in the anchor frame, its image
position through the scene camera, hand-object contact, the object's image box) and task
progress. `rollout_c` runs the same controller on `mujoco.mj_step` for the simulated robot
adapter and for the MJX-vs-C test. Control period = `substeps * model.TIMESTEP` seconds.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from cia_jax.priors.format import Priors
from cia_jax.priors.kinematics import matrix_to_axis_angle
from cia_jax.sim import camera, control, hand, model, randomize, rm65, scenes, success

N_CONTACT_C = 96  # MuJoCo C contacts are padded to this many rows for the shared observer


@struct.dataclass
class RolloutResult:
    """One rollout (or a batch, with a leading `[B]`).

    Attributes:
      priors: robot-side `Priors` with `T = steps` (tcp as the wrist, `K = 1` keypoint).
      success: bool task success (`success.py`).
      progress: `[T]` task progress (lift m / drawer travel m / door angle rad / erased frac).
      track_err: `[T]` max |measured - commanded| arm joint angle at the end of each period, rad.
      q: `[T, 6]` measured arm joints, rad.
      q_cmd: `[T, 6]` commanded arm joints, rad.
      joint_min: `[6]` minimum measured arm joints, rad; joint_max: `[6]` maximum.
      contact_count: `[T]` int, touching hand-object contact rows.
      object_pos: `[T, 3]` position of the task body (object / drawer / door / board), metres.
    """

    priors: Priors
    success: jax.Array
    progress: jax.Array
    track_err: jax.Array
    q: jax.Array
    q_cmd: jax.Array
    joint_min: jax.Array
    joint_max: jax.Array
    contact_count: jax.Array
    object_pos: jax.Array


@struct.dataclass
class StateView:
    """The simulator state the observer reads (same fields from MJX and MuJoCo C)."""

    qpos: jax.Array
    site_xpos: jax.Array
    site_xmat: jax.Array  # [nsite, 3, 3]
    geom_xpos: jax.Array
    geom_xmat: jax.Array  # [ngeom, 3, 3]
    xpos: jax.Array
    con_geom: jax.Array  # [N, 2] int
    con_dist: jax.Array  # [N], > 0 on padding
    con_pos: jax.Array  # [N, 3]


def view_mjx(d: mjx.Data) -> StateView:
    """`StateView` of an `mjx.Data`."""
    c = d._impl.contact
    return StateView(
        d.qpos, d.site_xpos, d.site_xmat, d.geom_xpos, d.geom_xmat, d.xpos, c.geom, c.dist, c.pos
    )


def view_c(m: mujoco.MjModel, d: mujoco.MjData) -> StateView:
    """`StateView` of a `mujoco.MjData`, contacts padded to `N_CONTACT_C` rows (numpy)."""
    n = min(d.ncon, N_CONTACT_C)
    geom = np.zeros((N_CONTACT_C, 2), np.int32)
    dist = np.ones(N_CONTACT_C, np.float32)
    pos = np.zeros((N_CONTACT_C, 3), np.float32)
    if n:
        geom[:n] = d.contact.geom[:n]
        dist[:n] = d.contact.dist[:n]
        pos[:n] = d.contact.pos[:n]
    f = lambda x: np.asarray(x, np.float32)
    return StateView(
        f(d.qpos), f(d.site_xpos), f(d.site_xmat).reshape(-1, 3, 3), f(d.geom_xpos),
        f(d.geom_xmat).reshape(-1, 3, 3), f(d.xpos), geom, dist, pos,
    )  # fmt: skip


def _box_corners(task: str, geom_size: jax.Array, layout: scenes.Layout, v: StateView):
    """`[8, 3]` corners of the task object's bounding box, anchor frame."""
    i = scenes.ids(task)
    if task == "grasp":
        gid = jnp.asarray(i["obj_geoms"])[layout.shape]
        s = geom_size[gid]
        ext = jnp.stack([s, jnp.stack([s[0]] * 3), jnp.stack([s[0], s[0], s[0] + s[1]])])
        ext = ext[layout.shape]
    else:  # drawer front, door panel, board
        key = {"open_drawer": "front", "close_drawer": "front", "wipe": None}.get(task, "panel")
        gid = int(i["obj_geoms"][0]) if key is None else i[key]
        ext = geom_size[gid]
    signs = jnp.asarray(np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T)
    return v.geom_xpos[gid] + (signs * ext) @ v.geom_xmat[gid].T


def observe(task, geom_size, layout, v: StateView, qpos0, erased):
    """Priors row, progress and diagnostics of one state; returns `(obs dict, erased)`."""
    i = scenes.ids(task)
    ng = v.geom_xpos.shape[0]
    is_hand = jnp.zeros(ng, bool).at[i["hand_geoms"]].set(True)
    is_obj = jnp.zeros(ng, bool).at[i["obj_geoms"]].set(True)
    g0, g1 = v.con_geom[:, 0], v.con_geom[:, 1]
    touch = v.con_dist < 0.0
    ho = touch & ((is_hand[g0] & is_obj[g1]) | (is_hand[g1] & is_obj[g0]))
    erased = success.erase_marks(task, erased, layout.marks, v.con_pos, ho)
    tcp = v.site_xpos[i["tcp"]]
    obs = dict(
        tcp=tcp,
        rot=matrix_to_axis_angle(v.site_xmat[i["tcp"]]),
        kp=camera.project(tcp)[None, :],
        contact=ho.any().astype(jnp.float32),
        box=camera.box_of(_box_corners(task, geom_size, layout, v)),
        progress=success.progress(task, v.qpos, qpos0, erased),
        n_contact=ho.sum().astype(jnp.int32),
        q=v.qpos[i["arm_qpos"]],
        obj=v.xpos[i["body"]],
    )
    return obs, erased


def _result(task, obs, q_cmd, layout, dt) -> RolloutResult:
    steps = obs["tcp"].shape[0]
    priors = Priors(
        wrist_pos=obs["tcp"], wrist_rot=obs["rot"], keypoints_2d=obs["kp"],
        contact=obs["contact"], object_box=obs["box"], mask=jnp.ones(steps, bool),
    )  # fmt: skip
    return RolloutResult(
        priors=priors,
        success=success.success(task, obs["progress"], layout, dt),
        progress=obs["progress"],
        track_err=jnp.max(jnp.abs(obs["q"] - q_cmd), axis=1),
        q=obs["q"],
        q_cmd=q_cmd,
        joint_min=obs["q"].min(axis=0),
        joint_max=obs["q"].max(axis=0),
        contact_count=obs["n_contact"],
        object_pos=obs["obj"],
    )


def initial_state(
    task: str,
    m: mjx.Model,
    layout: scenes.Layout,
    traj: jax.Array,
    dt: float,
    q0: jax.Array | None = None,
):
    """`(model, qpos0, q_cmd0)` with the layout applied and the arm at `q0 [6]`, the start
    joints carried with a plan (`adapt.feasible.feasible_plan_and_start`), or, when None, the
    IK of `traj[0]` on the branch the controller (period `dt`) follows `traj` best
    (`control.start_joints`)."""
    m, qpos0 = scenes.apply_layout(task, m, layout)
    if q0 is None:
        q0 = control.start_joints(traj, ik_seeds(), dt)
    q0 = jnp.asarray(q0, jnp.float32)
    qpos0 = qpos0.at[scenes.ids(task)["arm_qpos"]].set(q0)
    return m, qpos0, q0


def ik_seeds(n: int = 32) -> jax.Array:
    """`[n + 1, 6]` fixed IK seeds: `model.HOME_Q` and `n` draws within 80 % of the limits."""
    lim = 0.8 * jnp.asarray(rm65.JOINT_LIMIT, jnp.float32)
    draws = jax.random.uniform(jax.random.PRNGKey(0), (n, 6), jnp.float32, -lim, lim)
    return jnp.concatenate([jnp.asarray(model.HOME_Q, jnp.float32)[None], draws])


def commands(q_cmd: jax.Array, row: jax.Array, dt: float) -> tuple[jax.Array, jax.Array]:
    """Next arm joint command `[6]` and hand targets `[6]` for trajectory row `row [7]`."""
    return control.ik_step(q_cmd, row[:6], dt), hand.hand_targets(row[6])


def rollout(
    task: str,
    m: mjx.Model,
    layout: scenes.Layout,
    traj: jax.Array,
    substeps: int,
    dr_key: jax.Array | None = None,
    q0: jax.Array | None = None,
) -> RolloutResult:
    """One MJX rollout of `traj [steps, 7]` in `layout` (pure; jit / vmap it).

    Args:
      task: task name (static).
      m: the task's `mjx.Model` (`scenes.mjx_model(task)`).
      layout: scene layout.
      traj: `[steps, 7]` tcp position, axis-angle, gripper; anchor frame.
      substeps: physics steps per trajectory row (static).
      dr_key: optional PRNG key for `randomize.randomize` (domain randomisation).
      q0: optional `[6]` start joints carried with the plan (else `control.start_joints`).
    """
    dt = substeps * model.TIMESTEP
    m, qpos0, q0 = initial_state(task, m, layout, traj, dt, q0)
    if dr_key is not None:
        m = randomize.randomize(m, dr_key)
    ctrl0 = jnp.concatenate([q0, hand.hand_targets(traj[0, 6])])
    d = mjx.make_data(m).replace(qpos=qpos0, ctrl=ctrl0)
    d = mjx.forward(m, d)
    erased0 = jnp.zeros(scenes.N_MARKS, bool)

    def period(carry, row):
        d, q_cmd, erased = carry
        q_next, hand_t = commands(q_cmd, row, dt)

        def sub(d, k):
            a = (k + 1.0) / substeps
            ctrl = jnp.concatenate([q_cmd + a * (q_next - q_cmd), hand_t])
            return mjx.step(m, d.replace(ctrl=ctrl)), None

        d, _ = jax.lax.scan(sub, d, jnp.arange(substeps, dtype=jnp.float32))
        obs, erased = observe(task, m.geom_size, layout, view_mjx(d), qpos0, erased)
        return (d, q_next, erased), (obs, q_next)

    _, (obs, q_cmd) = jax.lax.scan(period, (d, q0, erased0), traj)
    return _result(task, obs, q_cmd, layout, dt)


@functools.cache
def make_rollout(task: str, steps: int, substeps: int, domain_rand: bool = False):
    """Cached jitted `fn(layout, traj[, dr_key][, q0]) -> RolloutResult` for `traj [steps, 7]`
    (`q0 [6]`: the plan's start joints; omitted, the start branch is searched)."""
    scenes.mj_model(scenes.check_task(task))
    m = scenes.mjx_model(task)
    if domain_rand:
        return jax.jit(lambda lay, tr, key, q0=None: rollout(task, m, lay, tr, substeps, key, q0))
    return jax.jit(lambda lay, tr, q0=None: rollout(task, m, lay, tr, substeps, q0=q0))


@functools.cache
def make_batched_rollout(task: str, steps: int, substeps: int, domain_rand: bool = False):
    """Cached jitted `vmap` of `make_rollout`: layouts `[B]`, trajectories `[B, steps, 7]`,
    optional start joints `[B, 6]` (last argument)."""
    m = scenes.mjx_model(scenes.check_task(task))
    if domain_rand:
        f = lambda lay, tr, key, q0=None: rollout(task, m, lay, tr, substeps, key, q0)
        return jax.jit(jax.vmap(f))
    return jax.jit(jax.vmap(lambda lay, tr, q0=None: rollout(task, m, lay, tr, substeps, q0=q0)))


# --- MuJoCo C twin -----------------------------------------------------------------------


@functools.cache
def _jitted(task: str, substeps: int):
    dt = substeps * model.TIMESTEP
    init = jax.jit(lambda lay, tr, q0: initial_state(task, scenes.mjx_model(task), lay, tr, dt, q0))
    cmd = jax.jit(lambda q, row: commands(q, row, dt))
    obs = jax.jit(lambda gs, lay, v, q0, er: observe(task, gs, lay, v, q0, er))
    res = jax.jit(lambda o, qc, lay: _result(task, o, qc, lay, dt))
    return init, cmd, obs, res


def rollout_c(
    task: str,
    layout: scenes.Layout,
    traj,
    substeps: int,
    mj: mujoco.MjModel | None = None,
    ctrl_delay: int = 0,
    on_period=None,
    q0=None,
) -> RolloutResult:
    """The same rollout on `mujoco.mj_step` (float64 physics, float32 controller and observer).

    Args:
      task, layout, traj, substeps: as in `rollout`.
      mj: a laid-out `MjModel` to use instead of `scenes.to_mj_model(task, laid-out model)`
        (the simulated robot passes a perturbed one).
      ctrl_delay: actuation delay in physics steps (controls reach the actuators this late).
      on_period: optional callback `(period, mujoco.MjData)` after each control period.
      q0: optional `[6]` start joints carried with the plan (else `control.start_joints`).
    """
    init, cmd, obs_fn, res = _jitted(task, substeps)
    traj = jnp.asarray(traj, jnp.float32)
    mx, qpos0, q_cmd = init(layout, traj, None if q0 is None else jnp.asarray(q0, jnp.float32))
    if mj is None:
        mj = scenes.to_mj_model(task, mx)
    d = mujoco.MjData(mj)
    d.qpos[:] = np.asarray(qpos0, np.float64)
    hand0 = np.asarray(hand.hand_targets(traj[0, 6]))
    d.ctrl[:] = np.concatenate([np.asarray(q_cmd), hand0])
    mujoco.mj_forward(mj, d)
    pending = [d.ctrl.copy() for _ in range(ctrl_delay)]
    erased = jnp.zeros(scenes.N_MARKS, bool)
    gs = jnp.asarray(mj.geom_size, jnp.float32)
    rows, cmds = [], []
    for t in range(traj.shape[0]):
        q_next, hand_t = cmd(q_cmd, traj[t])
        qa, qb, ht = np.asarray(q_cmd), np.asarray(q_next), np.asarray(hand_t)
        for k in range(substeps):
            a = (k + 1.0) / substeps
            pending.append(np.concatenate([qa + a * (qb - qa), ht]))
            d.ctrl[:] = pending.pop(0)
            mujoco.mj_step(mj, d)
        o, erased = obs_fn(gs, layout, view_c(mj, d), qpos0, erased)
        rows.append(o)
        cmds.append(q_next)
        q_cmd = q_next
        if on_period is not None:
            on_period(t, d)
    stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *rows)
    return res(stacked, jnp.stack(cmds), layout)


def make_batched_rollout_c(task: str, steps: int, substeps: int):
    """`fn(layouts [B], trajs [B, steps, 7], q0s [B, 6] | None) -> RolloutResult [B]` on
    MuJoCo C, one by one.

    The drop-in for `make_batched_rollout` on a machine without an accelerator: the same
    controller and observer (`rollout_c`), float64 physics, and on this project's 2-core CPU
    about 20x the throughput of MJX on the CPU (`benchmarks/README.md`, "Rollouts"); the
    MJX-vs-C agreement is tested per scene in `tests/sim/test_rollout.py`. Its results are
    stacked exactly as the MJX batch's are.
    """
    scenes.check_task(task)

    def batched(layouts, trajs, q0s=None):
        trajs = np.asarray(trajs, np.float32)
        if trajs.ndim != 3 or trajs.shape[1:] != (steps, 7):
            raise ValueError(
                f"make_batched_rollout_c({task!r}, {steps}, {substeps}): trajs must be "
                f"[B, {steps}, 7], got {list(trajs.shape)}"
            )
        out = []
        for b in range(trajs.shape[0]):
            lay = jax.tree_util.tree_map(lambda x, b=b: x[b], layouts)
            q0 = None if q0s is None else np.asarray(q0s[b], np.float32)
            out.append(rollout_c(task, lay, trajs[b], substeps, q0=q0))
        return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *out)

    return batched


def default_rollouts() -> str:
    """`"mjx"` when JAX's default backend is an accelerator, else `"c"` (MuJoCo C)."""
    return "mjx" if jax.default_backend() in ("gpu", "tpu", "cuda", "rocm") else "c"


def make_batched_simulator(task: str, steps: int, substeps: int, rollouts: str = "auto"):
    """The host's batched rollout: `"mjx"` (`make_batched_rollout`), `"c"`
    (`make_batched_rollout_c`) or `"auto"` (`default_rollouts()`)."""
    kind = default_rollouts() if rollouts == "auto" else rollouts
    if kind == "mjx":
        return make_batched_rollout(task, steps, substeps)
    if kind == "c":
        return make_batched_rollout_c(task, steps, substeps)
    raise ValueError(f"rollouts must be 'auto', 'mjx' or 'c', got {rollouts!r}")
