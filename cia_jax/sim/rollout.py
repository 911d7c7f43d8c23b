"""Batched rollouts of Cartesian trajectories in MJX, robot-side priors, and the MuJoCo C twin.
About 580 lines because the MJX rollout and its MuJoCo C twin share one observer and one
control step and stay side by side, so that a change to one is made to the other.

`make_rollout(task, steps, substeps)` returns a cached jitted `fn(layout, traj) -> RolloutResult`
(and `make_batched_rollout` its `vmap` over both arguments): the layout is written into the
model, the arm starts at the IK solution of `traj[0]`, then `lax.scan` over the `steps` rows
runs one differential-IK control period per row (`control.ik_step`) and `substeps` physics
steps inside it (arm joint targets interpolated linearly, hand targets from the gripper
command). After every row it records the robot priors (tcp in the anchor frame, its image
position through the recording camera, hand-object contact, the object's image box) and task
progress. The recording camera (`camera.recording_camera(layout)`, a third-person camera drawn
per scene like the human videos' cameras) is the default; every rollout function takes an
optional `cam` (`priors.camera.PinholeCamera`, batched like the layouts) to film it with
another (the head camera `camera.head_camera()`, a calibrated one). `rollout_c` runs the
same controller on `mujoco.mj_step` for the simulated robot adapter and for the MJX-vs-C
test. Control period = `substeps * model.TIMESTEP` seconds.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import mujoco
import mujoco.rollout
import numpy as np
from flax import struct
from mujoco import mjx

from cia_jax import tasks
from cia_jax.kinematics import rm65
from cia_jax.kinematics.rotations import matrix_to_axis_angle
from cia_jax.priors.camera import PinholeCamera
from cia_jax.priors.format import Priors
from cia_jax.sim import camera, control, hand, model, randomize, scenes, success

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


def _box_corners(task: str, geom_size: jax.Array, layout: scenes.Layout, v: StateView):
    """`[8, 3]` corners of the task object's bounding box (`Task.box_geom`), anchor frame."""
    gid, ext = tasks.get(task).box_geom(scenes.ids(task), geom_size, layout)
    signs = jnp.asarray(np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T)
    return v.geom_xpos[gid] + (signs * ext) @ v.geom_xmat[gid].T


def observe(task, geom_size, layout, v: StateView, qpos0, erased, cam: PinholeCamera):
    """Priors row, progress and diagnostics of one state, the keypoint and box seen by `cam`;
    returns `(obs dict, erased)`."""
    i = scenes.ids(task)
    ng = v.geom_xpos.shape[0]
    is_hand = jnp.zeros(ng, bool).at[i.hand_geoms].set(True)
    is_obj = jnp.zeros(ng, bool).at[i.obj.geoms].set(True)
    g0, g1 = v.con_geom[:, 0], v.con_geom[:, 1]
    touch = v.con_dist < 0.0
    ho = touch & ((is_hand[g0] & is_obj[g1]) | (is_hand[g1] & is_obj[g0]))
    erased = success.erase_marks(task, erased, layout.marks, v.con_pos, ho)
    tcp = v.site_xpos[i.tcp]
    obs = dict(
        tcp=tcp,
        rot=matrix_to_axis_angle(v.site_xmat[i.tcp]),
        kp=camera.project(tcp, cam)[None, :],
        contact=ho.any().astype(jnp.float32),
        box=camera.box_of(
            tasks.get(task).box_points(_box_corners(task, geom_size, layout, v), layout, erased),
            cam,
        ),
        progress=success.progress(task, v.qpos, qpos0, erased),
        n_contact=ho.sum().astype(jnp.int32),
        q=v.qpos[i.arm_qpos],
        obj=v.xpos[i.obj.body],
    )
    return obs, erased


def _result(task, obs, q_cmd, layout, dt) -> RolloutResult:
    steps = obs["tcp"].shape[0]
    priors = Priors(
        wrist_pos=obs["tcp"],
        wrist_rot=obs["rot"],
        keypoints_2d=obs["kp"],
        contact=obs["contact"],
        object_box=obs["box"],
        mask=jnp.ones(steps, bool),
    )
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
    qpos0 = qpos0.at[scenes.ids(task).arm_qpos].set(q0)
    return m, qpos0, q0


def ik_seeds(n: int = 0) -> jax.Array:
    """`[n + 1, 6]` fixed IK seeds: `model.HOME_Q` and `n` draws within 80 % of the limits.

    The start-branch search (`control.start_joints`) needs only the home seed (default
    `n = 0`): the eight closed-form branches it adds cover every IK solution. The draws serve a
    plain multi-start static IK (`control.pose_ik_multi`)."""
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
    cam: PinholeCamera | None = None,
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
      cam: optional camera filming the execution (else `camera.recording_camera(layout)`).
    """
    dt = substeps * model.TIMESTEP
    cam = camera.recording_camera(layout) if cam is None else cam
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
        obs, erased = observe(task, m.geom_size, layout, view_mjx(d), qpos0, erased, cam)
        return (d, q_next, erased), (obs, q_next)

    _, (obs, q_cmd) = jax.lax.scan(period, (d, q0, erased0), traj)
    return _result(task, obs, q_cmd, layout, dt)


@scenes.task_cache
def make_rollout(task: str, steps: int, substeps: int, domain_rand: bool = False):
    """Cached jitted `fn(layout, traj[, dr_key][, q0][, cam]) -> RolloutResult` for `traj
    [steps, 7]` (`q0 [6]`: the plan's start joints; omitted, the start branch is searched;
    `cam`: the camera filming it, omitted the scene's recording camera)."""
    scenes.mj_model(scenes.check_task(task))
    m = scenes.mjx_model(task)
    if domain_rand:
        return jax.jit(
            lambda lay, tr, key, q0=None, cam=None: rollout(
                task, m, lay, tr, substeps, key, q0, cam
            )
        )
    return jax.jit(
        lambda lay, tr, q0=None, cam=None: rollout(task, m, lay, tr, substeps, q0=q0, cam=cam)
    )


@scenes.task_cache
def make_batched_rollout(task: str, steps: int, substeps: int, domain_rand: bool = False):
    """Cached jitted `vmap` of `make_rollout`: layouts `[B]`, trajectories `[B, steps, 7]`,
    optional start joints `[B, 6]` and cameras `[B]` (the last arguments)."""
    m = scenes.mjx_model(scenes.check_task(task))
    if domain_rand:
        f = lambda lay, tr, key, q0=None, cam=None: rollout(
            task, m, lay, tr, substeps, key, q0, cam
        )
        return jax.jit(jax.vmap(f))
    f = lambda lay, tr, q0=None, cam=None: rollout(task, m, lay, tr, substeps, q0=q0, cam=cam)
    return jax.jit(jax.vmap(f))


# --- MuJoCo C twin -----------------------------------------------------------------------
#
# The controller is open loop in the measured state: each row's joint command follows from the
# previous command and the row alone (`control.ik_step`), and the hand targets from the gripper
# column. So a whole batch's actuator commands are one jitted call (`_c_controls`), the physics
# is MuJoCo's own threaded `mujoco.rollout` over open-loop controls (C threads, both cores), and
# the observer reads every period's state in one jitted scan (`_c_observe`). Per period the
# observer sees what `mj_step` leaves in `MjData` (and `mjx.step` in `mjx.Data`): the joint
# positions after the step, kinematics and contacts of the state the step started from.


@scenes.task_cache
def _c_controls(task: str, substeps: int):
    """Jitted `(layouts [B], trajs [B, T, 7], q0s [B, 6] | None) -> (qpos0 [B, nq],
    q_cmd [B, T, 6], ctrl0 [B, nu], ctrl [B, T * substeps, nu])`."""
    dt = substeps * model.TIMESTEP
    m = scenes.mjx_model(task)
    a = (jnp.arange(substeps, dtype=jnp.float32) + 1.0) / substeps

    def one(lay, tr, q0):
        _, qpos0, q0 = initial_state(task, m, lay, tr, dt, q0)
        q_cmd = control.track(q0, tr, dt)  # the per-row `commands`, row after row
        hand_t = jax.vmap(hand.hand_targets)(tr[:, 6])  # [T, nh]
        prev = jnp.concatenate([q0[None], q_cmd[:-1]])
        arm = prev[:, None, :] + a[None, :, None] * (q_cmd - prev)[:, None, :]  # [T, S, 6]
        hand_s = jnp.broadcast_to(hand_t[:, None, :], (*arm.shape[:2], hand_t.shape[-1]))
        ctrl = jnp.concatenate([arm, hand_s], axis=-1).reshape(-1, 6 + hand_t.shape[-1])
        ctrl0 = jnp.concatenate([q0, hand.hand_targets(tr[0, 6])])
        return qpos0, q_cmd, ctrl0, ctrl

    return jax.jit(jax.vmap(one))


@scenes.task_cache
def _c_observe(task: str, substeps: int):
    """Jitted `(geom_size [B, ngeom, 3], layouts [B], views StateView [B, T], qpos0 [B, nq],
    q_cmd [B, T, 6], cams PinholeCamera [B]) -> RolloutResult [B]`: the observer scanned over
    each rollout's periods."""
    dt = substeps * model.TIMESTEP

    def one(gs, lay, views, qpos0, q_cmd, cam):
        def period(erased, v):
            obs, erased = observe(task, gs, lay, v, qpos0, erased, cam)
            return erased, obs

        _, obs = jax.lax.scan(period, jnp.zeros(scenes.N_MARKS, bool), views)
        return _result(task, obs, q_cmd, lay, dt)

    return jax.jit(jax.vmap(one))


def _distinct_layouts(host) -> tuple[list, np.ndarray]:
    """`(firsts, which)` of a batched numpy `Layout [B]`: the row index of each distinct layout
    (bytes equal) in order of first appearance, and `which [B]`, each row's index into `firsts`.
    The leaves are joined into one `[B, bytes]` array first, so a row's key is one `tobytes`."""
    leaves = jax.tree_util.tree_leaves(host)
    n = int(np.shape(leaves[0])[0])
    rows = np.concatenate(
        [np.ascontiguousarray(x).reshape(n, -1).view(np.uint8) for x in leaves], axis=1
    )
    index: dict[bytes, int] = {}
    firsts, which = [], []
    for b, row in enumerate(rows):
        key = row.tobytes()
        if key not in index:
            index[key] = len(firsts)
            firsts.append(b)
        which.append(index[key])
    return firsts, np.asarray(which, int)


@scenes.task_cache
def _apply_layout_jit(task: str):
    return jax.jit(lambda lay: scenes.apply_layout(task, scenes.mjx_model(task), lay)[0])


def laid_out_mj_model(task: str, layout: scenes.Layout) -> mujoco.MjModel:
    """A fresh `mujoco.MjModel` of `task` with `layout` written into it (the C twin's scene)."""
    return scenes.to_mj_model(task, _apply_layout_jit(task)(layout))


def _threads() -> int:
    """C threads for `mujoco.rollout`: the cores this process may use, at most 8."""
    return max(1, min(8, len(os.sched_getaffinity(0))))


def rollout_c_batch(
    task: str,
    layouts,
    trajs,
    substeps: int,
    q0s=None,
    models: list[mujoco.MjModel] | None = None,
    ctrl_delays=None,
    on_period=None,
    cams: PinholeCamera | None = None,
    segments: list[int] | None = None,
) -> RolloutResult:
    """`B` rollouts on MuJoCo C (float64 physics, float32 controller and observer).

    Args:
      task: task name.
      layouts: `Layout` with a leading `[B]` axis.
      trajs: `[B, steps, 7]` trajectories.
      substeps: physics steps per trajectory row.
      q0s: optional `[B, 6]` start joints carried with the plans (else `control.start_joints`).
      models: optional `B` laid-out `MjModel`s (the simulated robot passes perturbed ones); by
        default one model per distinct layout, shared by every rollout in that layout.
      ctrl_delays: optional `[B]` actuation delays in physics steps (controls reach the
        actuators this late; until then the initial command holds).
      on_period: optional callback `(b, period, mujoco.MjData)` with the state after each
        control period of rollout `b` (rendering); the state is restored from the rollout.
      cams: optional `PinholeCamera` with a leading `[B]` filming each rollout (else each
        layout's `camera.recording_camera`).
      segments: optional row counts (summing to `B`): the jitted controller and observer run
        on each segment alone, the physics on all `B` rows in one threaded call. XLA's
        vectorised code can round a row differently in batches of different sizes, so a
        batch assembled from several callers' requests (the trials advanced together) gives
        each row bit for bit what that caller's own batch gives when `segments` are the
        callers' batch sizes. None: one segment.

    Returns:
      `RolloutResult` with a leading `[B]`, as `make_batched_rollout` gives.
    """
    trajs = np.asarray(trajs, np.float32)
    n, steps = trajs.shape[0], trajs.shape[1]
    cuts = _cuts(n, segments)
    layouts = jax.tree_util.tree_map(jnp.asarray, layouts)
    q0_in = None if q0s is None else jnp.asarray(q0s, jnp.float32)
    controls = _c_controls(task, substeps)
    parts = [
        controls(
            _rows(layouts, a, b), jnp.asarray(trajs[a:b]), None if q0_in is None else q0_in[a:b]
        )
        for a, b in cuts
    ]
    qpos0, q_cmd, ctrl0, ctrl = (_cat([p[i] for p in parts]) for i in range(4))
    qpos0, ctrl0, ctrl = (np.asarray(x, np.float64) for x in (qpos0, ctrl0, ctrl))
    if models is None:  # one laid-out model per distinct layout
        host = jax.tree_util.tree_map(np.asarray, layouts)
        firsts, which = _distinct_layouts(host)
        shared = [
            laid_out_mj_model(task, jax.tree_util.tree_map(lambda x, b=b: x[b], host))
            for b in firsts
        ]
        models = [shared[i] for i in which]
    delays = np.zeros(n, int) if ctrl_delays is None else np.asarray(ctrl_delays, int)
    nstep = steps * substeps
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    init, datas = [], {}
    for b in range(n):
        d = datas.setdefault(id(models[b]), mujoco.MjData(models[b]))
        mujoco.mj_resetData(models[b], d)
        d.qpos[:] = qpos0[b]
        d.ctrl[:] = ctrl0[b]
        mujoco.mj_forward(models[b], d)
        state = np.empty(mujoco.mj_stateSize(models[b], full))
        mujoco.mj_getState(models[b], d, state, full)
        init.append(state)
        if delays[b]:
            held = np.repeat(ctrl0[b][None], delays[b], axis=0)
            ctrl[b] = np.concatenate([held, ctrl[b]])[:nstep]
    threads = [mujoco.MjData(models[0]) for _ in range(min(_threads(), n))]
    states, _ = mujoco.rollout.rollout(models, threads, np.stack(init), ctrl, nstep=nstep)
    ngeom = models[0].ngeom
    stacked = jax.tree_util.tree_map(
        jnp.asarray, _record_views(models, datas, init, states, substeps, steps, on_period)
    )
    gs = jnp.asarray(np.stack([np.asarray(mj.geom_size, np.float32) for mj in models]))
    assert gs.shape[1] == ngeom
    if cams is None:
        cams = jax.vmap(camera.recording_camera)(layouts)
    qpos0 = jnp.asarray(qpos0, jnp.float32)
    obs = _c_observe(task, substeps)
    return jax.tree_util.tree_map(
        lambda *x: _cat(x),
        *[
            obs(*(_rows(x, a, b) for x in (gs, layouts, stacked, qpos0, q_cmd, cams)))
            for a, b in cuts
        ],
    )


def _record_views(models, datas, init, states, substeps: int, steps: int, on_period):
    """`StateView` `[B, steps, ...]` (numpy) of a threaded rollout's `states [B, nstep, nstate]`
    from `init [B][nstate]`: per control period, the kinematics and contacts of the state the
    period's last physics step started from (what that step's observation would have read) and
    the joints the period ended with. Written straight into preallocated arrays: per period
    one `mj_setState` and one `mj_fwdPosition` in C and a few array copies, instead of a
    `StateView` built per period and the periods stacked afterwards (the rollout of
    1,024 plans x 64 periods in `benchmarks.tscem --popsize 1024 --rollouts c`: 12.0 s -> 8.7 s,
    2026-12-20; the same values, bit for bit, checked on 256 rollouts)."""
    n, m0 = len(models), models[0]
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nq, ns, ng, nb, nc_max = m0.nq, m0.nsite, m0.ngeom, m0.nbody, N_CONTACT_C
    site_xpos = np.zeros((n, steps, ns, 3), np.float32)
    site_xmat = np.zeros((n, steps, ns, 9), np.float32)
    geom_xpos = np.zeros((n, steps, ng, 3), np.float32)
    geom_xmat = np.zeros((n, steps, ng, 9), np.float32)
    xpos = np.zeros((n, steps, nb, 3), np.float32)
    con_geom = np.zeros((n, steps, nc_max, 2), np.int32)
    con_dist = np.ones((n, steps, nc_max), np.float32)
    con_pos = np.zeros((n, steps, nc_max, 3), np.float32)
    # qpos is the state vector's slice after the time (mjSTATE_FULLPHYSICS: time, qpos, ...)
    qpos = np.asarray(states[:, substeps - 1 :: substeps, 1 : 1 + nq], np.float32)
    # The state period t's last step started from: `states` row t * substeps + substeps - 2,
    # or the initial state where that is -1 (one substep a period, t = 0). Indexed, not copied.
    first = np.arange(steps) * substeps + substeps - 2

    def record(rows, own):
        for b in rows:
            mj = models[b]
            d = own.get(id(mj))
            if d is None:
                d = own[id(mj)] = mujoco.MjData(mj)
            ends = states[b, substeps - 1 :: substeps]  # [T, nstate]: after each period
            for t in range(steps):
                start = init[b] if first[t] < 0 else states[b, first[t]]
                mujoco.mj_setState(mj, d, start, full)
                mujoco.mj_fwdPosition(mj, d)  # kinematics, contacts the period's last step used
                site_xpos[b, t] = d.site_xpos
                site_xmat[b, t] = d.site_xmat
                geom_xpos[b, t] = d.geom_xpos
                geom_xmat[b, t] = d.geom_xmat
                xpos[b, t] = d.xpos
                k = min(d.ncon, nc_max)
                if k:
                    c = d.contact
                    con_geom[b, t, :k] = c.geom[:k]
                    con_dist[b, t, :k] = c.dist[:k]
                    con_pos[b, t, :k] = c.pos[:k]
                if on_period is not None:
                    mujoco.mj_setState(mj, d, ends[t], full)
                    mujoco.mj_forward(mj, d)
                    on_period(b, t, d)

    # MuJoCo's functions release the GIL: the rows are split over the rollout's threads, each
    # with its own MjData (one thread where a callback renders, in order).
    workers = 1 if on_period is not None else min(_threads(), n)
    if workers == 1:
        record(range(n), datas)
    else:
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(lambda rows: record(rows, {}), np.array_split(np.arange(n), workers)))
    return StateView(
        qpos,
        site_xpos,
        site_xmat.reshape(n, steps, ns, 3, 3),
        geom_xpos,
        geom_xmat.reshape(n, steps, ng, 3, 3),
        xpos,
        con_geom,
        con_dist,
        con_pos,
    )


def _cuts(n: int, segments: list[int] | None) -> list[tuple[int, int]]:
    """`[(start, end)]` row ranges of `segments` (row counts summing to `n`; None: one)."""
    if segments is None:
        return [(0, n)]
    sizes = [int(k) for k in segments]
    if sum(sizes) != n or min(sizes, default=1) < 1:
        raise ValueError(f"segments {sizes} must be positive row counts summing to the batch {n}")
    ends = np.cumsum(sizes)
    return list(zip((ends - sizes).tolist(), ends.tolist(), strict=True))


def _bucket(n: int, floor: int = 0) -> int:
    """The padded batch size of `n` rows: the next power of two, and at least `floor`."""
    return max(int(floor), 1 << max(0, int(n) - 1).bit_length())


def _pad_rows(tree, n: int, size: int):
    """`tree`'s leaves `[n, ...]` padded to `size` rows with copies of row 0 (a valid input,
    so the padding rolls out like any other row and is dropped after)."""
    if size == n:
        return tree
    return jax.tree_util.tree_map(
        lambda x: jnp.concatenate([x, jnp.broadcast_to(x[:1], (size - n, *jnp.shape(x)[1:]))]),
        tree,
    )


def _rows(tree, a: int, b: int):
    """Rows `a:b` of every leaf of `tree` (no copy when that is all of them)."""
    return jax.tree_util.tree_map(lambda x: x[a:b], tree)


def _cat(xs):
    """Concatenates along the batch axis (the one part as it is)."""
    return xs[0] if len(xs) == 1 else jnp.concatenate(xs)


def rollout_c(
    task: str,
    layout: scenes.Layout,
    traj,
    substeps: int,
    mj: mujoco.MjModel | None = None,
    ctrl_delay: int = 0,
    on_period=None,
    q0=None,
    cam: PinholeCamera | None = None,
) -> RolloutResult:
    """One rollout on `mujoco.mj_step` (float64 physics, float32 controller and observer): the
    batch of one of `rollout_c_batch`.

    Args:
      task, layout, traj, substeps: as in `rollout`.
      mj: a laid-out `MjModel` to use instead of `laid_out_mj_model(task, layout)` (the
        simulated robot passes a perturbed one).
      ctrl_delay: actuation delay in physics steps (controls reach the actuators this late).
      on_period: optional callback `(period, mujoco.MjData)` after each control period.
      q0: optional `[6]` start joints carried with the plan (else `control.start_joints`).
      cam: optional camera filming it (else `camera.recording_camera(layout)`).
    """
    lays = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], layout)
    res = rollout_c_batch(
        task,
        lays,
        np.asarray(traj, np.float32)[None],
        substeps,
        q0s=None if q0 is None else np.asarray(q0, np.float32)[None],
        models=None if mj is None else [mj],
        ctrl_delays=[ctrl_delay],
        on_period=None if on_period is None else (lambda b, t, d: on_period(t, d)),
        cams=None if cam is None else jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], cam),
    )
    return jax.tree_util.tree_map(lambda x: x[0], res)


def make_batched_rollout_c(task: str, steps: int, substeps: int):
    """`fn(layouts [B], trajs [B, steps, 7], q0s [B, 6] | None, cams [B] | None) ->
    RolloutResult [B]` on MuJoCo C (`rollout_c_batch`).

    The drop-in for `make_batched_rollout` on a machine without an accelerator: the same
    controller and observer, float64 physics in MuJoCo's threaded `rollout`, one laid-out
    model per distinct layout; the MJX-vs-C agreement is tested per scene in
    `tests/sim/test_rollout.py`. Its results are stacked exactly as the MJX batch's are.
    """
    scenes.check_task(task)

    def batched(layouts, trajs, q0s=None, cams=None, segments=None):
        trajs = np.asarray(trajs, np.float32)
        if trajs.ndim != 3 or trajs.shape[1:] != (steps, 7):
            raise ValueError(
                f"make_batched_rollout_c({task!r}, {steps}, {substeps}): trajs must be "
                f"[B, {steps}, 7], got {list(trajs.shape)}"
            )
        return rollout_c_batch(task, layouts, trajs, substeps, q0s, cams=cams, segments=segments)

    return batched


def default_rollouts() -> str:
    """`"mjx"` when JAX's default backend is an accelerator, else `"c"` (MuJoCo C)."""
    return "mjx" if jax.default_backend() in ("gpu", "tpu", "cuda", "rocm") else "c"


def make_batched_simulator(task: str, steps: int, substeps: int, rollouts: str = "auto"):
    """The host's batched rollout `fn(layouts [B], trajs [B, steps, 7], q0s [B, 6] | None,
    cams [B] | None, segments=None) -> RolloutResult [B]`: `"mjx"` (`make_batched_rollout`),
    `"c"` (`make_batched_rollout_c`) or `"auto"` (`default_rollouts()`).

    `segments` (row counts summing to `B`, one per caller whose rows share the batch) makes
    each row what that caller's own batch gives it on the CPU: every jitted piece runs per
    segment (MuJoCo C's controller and observer, `rollout_c_batch`; the MJX program), since
    XLA's vectorised code can round a row differently in batches of different sizes (MJX rows
    of a batch of 16 against 8: rewards 2.6e-8 apart). On an accelerator the MJX rows of all
    segments run in one call, padded with copies of row 0 to a power of two that never
    shrinks below the largest this simulator has run (`_bucket`): there a batch's wall time
    hardly grows with its rows, a compile takes one to two minutes, and results were not
    bit-reproducible anyway (a resumed GPU run's re-evaluated populations differed,
    `benchmarks/README.md`). None: one batch."""
    kind = default_rollouts() if rollouts == "auto" else rollouts
    if kind == "mjx":
        mjx_batch = make_batched_rollout(task, steps, substeps)
        on_accelerator = default_rollouts() == "mjx"
        largest = [0]

        def batched(layouts, trajs, q0s=None, cams=None, segments=None):
            n = int(np.shape(trajs)[0])
            args = (layouts, trajs, q0s, cams)
            if not on_accelerator:
                parts = [mjx_batch(*_rows(args, a, b)) for a, b in _cuts(n, segments)]
                return jax.tree_util.tree_map(lambda *x: _cat(x), *parts)
            _cuts(n, segments)  # validated; the rows run together
            largest[0] = size = _bucket(n, largest[0])
            return _rows(mjx_batch(*_pad_rows(args, n, size)), 0, n)

        return batched
    if kind == "c":
        return make_batched_rollout_c(task, steps, substeps)
    raise ValueError(f"rollouts must be 'auto', 'mjx' or 'c', got {rollouts!r}")
