"""Embedded synthetic human demonstrations for the six tasks.

Each video is produced the way a real one would be seen by the extraction pipeline of
Sec. 3.1: a human body (SMPL-X 22-joint chain with a random height and arm proportions) is
driven through a task-shaped motion (approach, contact, manipulate, retreat) by inverse
kinematics of the spine and right arm; a camera at a random pose films it; the object moves
with the task (the grasped object lifts, the drawer slides, the door swings, the box of the
marks not yet wiped shrinks); body pose, 2D keypoints, object boxes and contact are corrupted
by extraction noise and dropped detections; the action priors are then retargeted to the
pelvis anchor and Savitzky-Golay smoothed. Per video: viewpoint, embodiment, layout, speed (non-uniform time
warps) and pauses vary. Deterministic for a seed.

Everything is one jitted, vmapped function shared by all tasks (a task is a set of plan
parameters), so generating a data set compiles once.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax import tasks as task_defs
from cia_jax.kinematics.rotations import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    rot_z,
    unwrap_axis_angle,
)
from cia_jax.priors import kinematics as kin
from cia_jax.priors.camera import sample_camera
from cia_jax.priors.format import Priors, priors_from_arrays
from cia_jax.priors.smoothing import smooth_priors_arrays
from cia_jax.tasks import N_MARKS, motion, wipe

TASKS = task_defs.TASKS
FPS = 30.0
T_MAX = 150  # static frame budget; real lengths vary (about 60-140 frames)
N_PHASES = 4  # 0 approach, 1 reach and close, 2 manipulate, 3 retreat / hold
_IK_JOINTS = np.array([3, 6, 9, 14, 17, 19, 21])  # spine1-3, r_collar, r_shoulder, r_elbow, r_wrist
_KEYPOINT_ORDER = np.array([21] + [j for j in range(22) if j != 21])  # index 0 = right wrist
EXTRA_KEYS = ("target", "contact_point")


def _u(key, lo_hi, shape=()):
    lo, hi = lo_hi
    return jax.random.uniform(key, shape, minval=lo, maxval=hi)


CHUNK = 16  # videos rendered per compiled call
REF_SAMPLES = 121  # resolution of the task motion the demonstrator follows
N_WARP = 6  # time-warp segments


def _plan(task: str, key: jax.Array) -> dict:
    """Task plan of one demonstration: a layout drawn as the robot's scenes are, then the plan."""
    lay = task_defs.get(task).sample_layout(key)
    return plan_from_layout(task, lay, jax.random.fold_in(key, 7))


def contact_tcp(task: str, layout) -> jax.Array:
    """`[3]` tool position at contact for a scene layout (anchor frame): where the hand's tool
    point is when it closes on (or first presses) the layout's target.

    This turns the object position an RGBD calibration gives (the paper's VE) into the contact
    point C(tau) of a trajectory, using the hand geometry the demonstrations share with the
    robot hand.
    """
    plan = plan_from_layout(task, layout, None)
    i = jnp.argmax(plan["ref_contact"] > 0.5)
    return plan["ref"][i, :3]


def plan_from_layout(task: str, lay, key: jax.Array | None) -> dict:
    """Task plan in the anchor frame for a scene layout (`cia_jax.tasks.Layout`).

    The demonstrator's hand performs the task-shaped motion (approach, contact, manipulate,
    retreat) that a hand of the robot hand's geometry needs in this layout: the task's scripted
    motion (`Task.reference`; tool x = palm normal, z = fingers), sampled at `REF_SAMPLES`
    points of normalised time, with the object moving as `Task.demo_object` says. Human timing
    (warps, pauses), the approach from the rest pose, embodiment, viewpoint and noise are added
    by `_render`. Contact is `Task.demo_contact`: the closed hand, or for wiping the fingertips
    on the board.
    """
    t = task_defs.get(task)
    k = jax.random.split(jax.random.PRNGKey(0) if key is None else key, 6)
    ref = t.reference(lay, REF_SAMPLES)
    # demonstrator imprecision (none when planning for a robot: key None)
    slop = jnp.zeros(3) if key is None else jax.random.normal(k[0], (3,)) * 0.003
    ref = ref.at[:, :3].add(slop)
    plan = dict(ref=ref, ref_contact=t.demo_contact(ref), target=lay.target, **t.demo_object(lay))
    hr = task_defs.HOME_RANGES
    plan["home"] = jnp.array([_u(k[1], hr["x"]), _u(k[2], hr["y"]), _u(k[3], hr["z"])])
    plan["home_rot"] = axis_angle_to_matrix(ref[0, 3:6])  # rest pose already oriented for the task
    return plan


def _slerp(r0, r1, s):
    rel = matrix_to_axis_angle(r0.T @ r1)
    return r0 @ axis_angle_to_matrix(rel * s)


def _ref_at(plan, u):
    """Reference pose `(pos [3], rot [3,3], contact)` at normalised time u in [0, 1]."""
    x = jnp.clip(u, 0.0, 1.0) * (REF_SAMPLES - 1)
    i = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, REF_SAMPLES - 2)
    w = x - i
    ref = plan["ref"]
    pos = ref[i, :3] * (1 - w) + ref[i + 1, :3] * w
    r0, r1 = axis_angle_to_matrix(ref[i, 3:6]), axis_angle_to_matrix(ref[i + 1, 3:6])
    contact = jnp.where(w < 0.5, plan["ref_contact"][i], plan["ref_contact"][i + 1])
    return pos, _slerp(r0, r1, w), contact


def _phase_marks(plan):
    """Normalised times of contact onset, end of contact and end of motion in the reference."""
    c = plan["ref_contact"]
    n = REF_SAMPLES - 1
    u_on = jnp.argmax(c > 0.5) / n
    u_off = (n - jnp.argmax(c[::-1] > 0.5)) / n
    moving = jnp.linalg.norm(plan["ref"][:, :3] - plan["ref"][-1, :3], axis=1) > 0.002
    u_still = (n - jnp.argmax(moving[::-1])) / n
    return u_on, jnp.minimum(u_off, u_still)


def _wrist_targets(plan, times, t_app, t_knots, u_knots):
    """Per-frame planned tool pose, contact, phase and object state (a scan over frames)."""
    u_on, u_end = _phase_marks(plan)
    p_on, _, _ = _ref_at(plan, u_on)
    p0, r0, _ = _ref_at(plan, 0.0)

    def frame(erased, t):
        s = motion.min_jerk(t / t_app)
        u = jnp.interp(t - t_app, t_knots, u_knots)
        pr, rr, cr = _ref_at(plan, u)
        approach = t < t_app
        home = plan["home"]
        # Straight from the rest pose, or along the two straight legs through `via`.
        legs = motion.two_legs(home, plan["via"], p0, s)
        line = home + (p0 - home) * s
        pos = jnp.where(approach, jnp.where(plan["has_via"] > 0.5, legs, line), pr)
        rot = jnp.where(approach, _slerp(plan["home_rot"], r0, s), rr)
        contact = jnp.where(approach, 0.0, cr)
        phase = jnp.where(approach, 0, jnp.where(u < u_on, 1, jnp.where(u <= u_end, 2, 3)))
        # Object state: attached translation, or the door angle along the contact progress.
        prog = jnp.clip((u - u_on) / jnp.maximum(u_end - u_on, 1e-3), 0.0, 1.0) * (u >= u_on)
        a0, a1 = plan["angles"][0], plan["angles"][1]
        rz = rot_z((a1 - a0) * prog * plan["hinge"])
        disp = jnp.where(
            (u >= u_on) & ~approach, _ref_at(plan, jnp.minimum(u, u_end))[0] - p_on, 0.0
        )
        g = plan["hinge_pos"]
        corners = jax.vmap(lambda x: g + rz @ (x - g))(plan["corners"]) + disp * plan["attach"]
        # Marks: erased once the touching wiping fingertip passes within the robot's radius.
        tip = pos + rot @ plan["tip"]
        near = jnp.linalg.norm((plan["marks"] - tip)[:, :2], axis=1) < wipe.ERASE_RADIUS
        erased = erased | (near & (contact > 0.5))
        return erased, (pos, rot, contact, phase, corners, erased)

    _, out = jax.lax.scan(frame, jnp.zeros(N_MARKS, bool), times)
    return out


def _arm_ik(targets_pos, targets_rot, offsets, base_pose):
    """Spine + right-arm IK per frame (damped Gauss-Newton, warm-started along time)."""
    c = jnp.asarray(kin.SMPL_TO_ANCHOR, jnp.float32)
    tool = jnp.asarray(kin.WRIST_TO_TOOL, jnp.float32)
    reg = jnp.array([8.0, 8.0, 8.0, 4.0, 0.3, 0.3, 0.5])[:, None] * jnp.ones((1, 3))

    chain_off = offsets[_IK_JOINTS]

    def fk(params):
        # Only the pelvis -> right-wrist chain matters for the wrist (root rotation zeroed).
        local = axis_angle_to_matrix(params.reshape(7, 3))
        pos, rot = jnp.zeros(3), jnp.eye(3)
        for i in range(7):
            pos = pos + rot @ chain_off[i]
            rot = rot @ local[i]
        return c @ pos, c @ rot @ c.T @ tool

    def residual(params, tp, tr, prev):
        p, r = fk(params)
        rot_err = matrix_to_axis_angle(tr.T @ r)
        damp = jnp.sqrt(reg.reshape(-1)) * 0.05 * (params - prev)
        return jnp.concatenate([(p - tp) * 10.0, rot_err * 1.0, damp])

    def solve(params, tp, tr, iters):
        def it(x, _):
            res = residual(x, tp, tr, params)
            jac = jax.jacfwd(residual)(x, tp, tr, params)
            step = jnp.linalg.solve(jac.T @ jac + 1e-3 * jnp.eye(21), jac.T @ res)
            return x - step, None

        x, _ = jax.lax.scan(it, params, None, length=iters)
        return x

    init = (
        jnp.zeros(21)
        .at[12:15]
        .set(jnp.array([0.0, 0.0, 1.2]))
        .at[15:18]
        .set(jnp.array([0.0, -0.6, 0.0]))
    )
    first = solve(init, targets_pos[0], targets_rot[0], 40)

    def step(prev, tgt):
        x = solve(prev, tgt[0], tgt[1], 4)
        return x, x

    _, sols = jax.lax.scan(step, first, (targets_pos, targets_rot))
    return jax.vmap(lambda s: base_pose.at[_IK_JOINTS - 1].set(s.reshape(7, 3)))(sols)


@jax.jit
def _render(plan: dict, key: jax.Array) -> dict:
    """One video from its plan: timing, IK, camera, object, noise, retarget, smoothing."""
    k = jax.random.split(key, 16)
    # Timing: an approach from the rest pose, then the task motion under a random monotone
    # time warp (per-segment speeds) with random pauses.
    t_app = jax.random.uniform(k[0], (), minval=0.4, maxval=0.8)
    t_app = jnp.where(plan["has_via"] > 0.5, 1.5 * t_app, t_app)  # the way round takes longer
    dur = jax.random.uniform(k[1], (), minval=1.6, maxval=2.6)
    seg = dur / N_WARP / jax.random.uniform(k[2], (N_WARP,), minval=0.6, maxval=1.5)
    pause = jnp.where(jax.random.uniform(k[3], (N_WARP,)) < 0.2, 0.35, 0.0)
    t_knots = jnp.cumsum(jnp.stack([seg, pause + 1e-3], axis=1).reshape(-1))
    t_knots = jnp.concatenate([jnp.zeros(1), t_knots])
    u_knots = jnp.concatenate([jnp.zeros(1), jnp.repeat(jnp.arange(1, N_WARP + 1) / N_WARP, 2)])
    total = t_app + t_knots[-1]
    length = jnp.clip(jnp.floor(total * FPS).astype(jnp.int32) + 1, 40, T_MAX)
    times = jnp.minimum(jnp.arange(T_MAX) / FPS, total)
    pos, rot, contact, phase, corners, erased = _wrist_targets(plan, times, t_app, t_knots, u_knots)
    # Embodiment and posture.
    height = jax.random.uniform(k[4], (), minval=1.55, maxval=1.90)
    arm = jax.random.uniform(k[5], (), minval=0.93, maxval=1.08)
    offsets = kin.rest_offsets(height, arm)
    base_pose = jax.random.normal(k[6], (21, 3)) * 0.04
    base_pose = base_pose.at[15].add(jnp.array([0.0, 0.0, -1.2]))  # left arm hangs down
    body_pose = _arm_ik(pos, rot, offsets, base_pose)
    # Camera: random viewpoint in front of the person, looking between pelvis and object.
    cam = sample_camera(k[7:12], plan["target"])
    eye, world_to_cam, focal, center = cam.eye, cam.world_to_cam, cam.focal, cam.center
    c = jnp.asarray(kin.SMPL_TO_ANCHOR, jnp.float32)
    root = world_to_cam @ c  # body canonical -> camera
    global_orient = jnp.broadcast_to(matrix_to_axis_angle(root), (T_MAX, 3))
    transl = world_to_cam @ (-eye)
    # Extraction noise on the estimated body pose (the OSX-style mesh recovery).
    noisy_pose = body_pose + jax.random.normal(k[12], body_pose.shape) * 0.01
    joints = jax.vmap(lambda go, bp: kin.forward_kinematics(go, bp, offsets, transl)[0])(
        global_orient, noisy_pose
    )
    kp = kin.project(joints, focal, center)[:, _KEYPOINT_ORDER]
    kp = kp + jax.random.normal(k[13], kp.shape) * 0.003
    # Object box from the object's own 3D motion.
    cam_pts = jnp.einsum("ij,tkj->tki", world_to_cam, corners - eye)
    px = kin.project(cam_pts, focal, center)
    # Wiping: the box of the marks not yet wiped, as the robot's cameras see it.
    mark_pts = jax.vmap(wipe.remaining_marks_points, in_axes=(None, 0))(plan["marks"], ~erased)
    mark_cam = jnp.einsum("ij,tmj->tmi", world_to_cam, mark_pts - eye)
    mpx = kin.project(mark_cam, focal, center)
    box_obj = jnp.concatenate([px.min(axis=1), px.max(axis=1)], axis=1)
    box_marks = jnp.concatenate([mpx.min(axis=1), mpx.max(axis=1)], axis=1)
    box = jnp.where(plan["wipe"] > 0.5, box_marks, box_obj)
    box = box + jax.random.normal(k[14], box.shape) * 0.004
    # Dropped detections: the detector misses ~6% of frames; the tracker holds the last box.
    drop = jax.random.uniform(k[15], (T_MAX,)) < 0.06
    drop = drop.at[0].set(False)
    idx = jax.lax.cummax(jnp.where(drop, 0, jnp.arange(T_MAX)))
    box = box[idx]
    # Noisy per-frame contact detector (Faster-RCNN style): flips near transitions.
    flip = jax.random.uniform(jax.random.fold_in(key, 99), (T_MAX,)) < 0.04
    contact_obs = jnp.where(flip, 1.0 - contact, contact)
    wrist_pos, wrist_rot = jax.vmap(kin.retarget, in_axes=(0, 0, None))(
        global_orient, noisy_pose, offsets
    )
    wrist_rot = unwrap_axis_angle(wrist_rot)  # continuous in time (fingers-down is near pi)
    streams = dict(
        wrist_pos=wrist_pos,
        wrist_rot=wrist_rot,
        keypoints_2d=jnp.clip(kp, 0.0, 1.0),
        contact=contact_obs,
        object_box=jnp.clip(box, 0.0, 1.0),
    )
    # Savitzky-Golay smoothing of the first `length` frames (Sec. 3.1), here, at the padded
    # size: one compilation for every video length.
    return dict(
        **smooth_priors_arrays(streams, length=length),
        body_pose=noisy_pose,
        global_orient=global_orient,
        phase=phase,
        length=length,
        target=plan["target"],
        contact_point=_ref_at(plan, _phase_marks(plan)[0])[0],
        planned_pos=pos,
        true_body_pose=body_pose,
    )


_render_batch = jax.jit(jax.vmap(_render))


def _finish(out: dict, i: int) -> dict:
    """Crops one rendered (and smoothed) video to its length (host side)."""
    t = int(out["length"][i])
    arrays = {
        k: np.asarray(out[k][i, :t])
        for k in ("wrist_pos", "wrist_rot", "keypoints_2d", "contact", "object_box")
    }
    arrays["body_pose"] = np.asarray(out["body_pose"][i, :t])
    arrays["global_orient"] = np.asarray(out["global_orient"][i, :t])
    arrays["phase"] = np.asarray(out["phase"][i, :t], np.int32)
    return arrays


@functools.lru_cache(maxsize=8)
def _plan_batch_fn(task: str):
    return jax.jit(jax.vmap(lambda k: _plan(task, k)))


def generate_arrays(task: str, n: int, seed: int) -> list[dict]:
    """`n` videos of `task` as dicts of numpy arrays in the priors-file format.

    Two extra keys are not priors and are dropped before saving: `target` `[3]` (the object
    point the hand acts on, the inversion's VE) and `contact_point` `[3]` (the tool position
    planned at contact).

    Args:
      task: one of `TASKS`.
      n: number of videos.
      seed: integer seed; the same `(task, n, seed)` gives the same videos, and video `i` of a
        larger `n` equals video `i` of a smaller one.
    """
    task_defs.check_task(task)
    videos = []
    for start in range(0, n, CHUNK):  # fixed-size chunks: one compilation for any n
        idx = jnp.arange(start, start + CHUNK)
        keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(seed), i))(idx)
        plan_keys, render_keys = jax.vmap(lambda k: jax.random.split(k))(keys).transpose(1, 0, 2)
        plans = _plan_batch_fn(task)(plan_keys)
        out = jax.device_get(_render_batch(plans, render_keys))
        for i in range(min(CHUNK, n - start)):
            arrays = _finish(out, i)
            arrays["target"] = np.asarray(out["target"][i])
            arrays["contact_point"] = np.asarray(out["contact_point"][i])
            videos.append(arrays)
    return videos


def video_on_layout(task: str, layout, key: jax.Array) -> Priors:
    """One validated, unpadded demonstration of `task` performed in a given scene `layout`
    (`cia_jax.tasks.Layout`), with the demonstrator's timing, body, camera and noise
    drawn from `key`: a human replay a robot can execute in that very scene."""
    k_plan, k_render = jax.random.split(key)
    out = jax.device_get(_render(plan_from_layout(task, layout, k_plan), k_render))
    arrays = _finish(jax.tree_util.tree_map(lambda x: np.asarray(x)[None], out), 0)
    return priors_from_arrays(arrays, f"synthetic:{task}:on-layout")


def generate_videos(task: str, n: int, seed: int) -> list[Priors]:
    """`n` validated, unpadded `Priors` of `task` (with body pose and phase labels)."""
    return [
        priors_from_arrays(
            {k: v for k, v in a.items() if k != "target"}, f"synthetic:{task}:{seed}:{i}"
        )
        for i, a in enumerate(generate_arrays(task, n, seed))
    ]
