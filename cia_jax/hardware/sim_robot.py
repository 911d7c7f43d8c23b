"""`SimRobot`: the default adapter, a simulated RM65 standing in for the real arm.

It executes `[steps, 7]` trajectories in MuJoCo C (`cia_jax.sim.rollout.rollout_c_batch`, the same
model and controller as the MJX rollouts) on a *perturbed* copy of the scene, so that what the
host planned in MJX and what the "robot" does differ as they would on hardware. Its JAX work
(start IK, safety checks, controller, observer) runs on the host CPU also where JAX's default
device is an accelerator (`_on_host`), as a real arm's does. The perturbations:

- object pose: the scene's object (object, handle, board and its marks) is displaced from
  where the host believes it is by a calibration error (Gaussian, `object_sigma` per axis in
  x and y), fixed per scene;
- physics: friction, masses, inertia, joint damping and actuator gains scaled by
  `cia_jax.sim.randomize.randomize`, fixed per scene;
- actuation delay: controls reach the actuators 0..`max_delay_steps` physics steps late,
  drawn per execution from the scene, the seed and the execution's id (`execution_id`, the
  log record's `tNNN/iK/eJJJ`), never from a counter in this object: a resumed run, which
  reads earlier executions back instead of executing them, draws the same delays;
- camera: the execution is filmed by the scene's recording camera
  (`cia_jax.sim.camera.recording_camera` of the layout the host believes, the camera the
  host's rollouts film with; it stays where it was placed when the object is displaced), and
  the recorded 2D keypoints and object box get a calibration error, shifted and scaled in the
  image (`camera_shift`, `camera_scale`), fixed per scene.

The success flag comes from the task's detector on the true (perturbed) scene. Every
trajectory first passes the shared safety checks, exactly as on the real arm.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.hardware.base import (
    AdapterBase,
    Execution,
    ExecutionRequest,
    SafetyError,
    SafetyReport,
)
from cia_jax.hardware.realman import resample
from cia_jax.hardware.safety import SafetyConfig, check_trajectory, resolve_start, well_formed
from cia_jax.kinematics.rotations import unwrap_axis_angle
from cia_jax.priors.format import Priors
from cia_jax.sim import camera, control, randomize, scenes
from cia_jax.sim import model as sim_model
from cia_jax.sim.rollout import ik_seeds, rollout_c_batch

DR_FIELDS = ("pair_friction", "dof_damping", "actuator_gainprm", "actuator_biasprm")


@functools.partial(jax.jit, static_argnames="dt")
def _start_ik(traj: jax.Array, dt: float) -> jax.Array:
    """`[6]` joints where the simulated arm starts for `traj [steps, 7]` (rows `dt` apart) when
    no start comes with it: `rollout.initial_state`'s choice, the branch its controller follows
    the trajectory best."""
    return control.start_joints(traj, ik_seeds(), dt)


@jax.jit
def _recorded(priors: Priors, shift: jax.Array, scale: jax.Array) -> Priors:
    """The recorded priors of a batch of executions `[B, T]`: keypoints and box through each
    scene's camera calibration error (`shift [B, 2]`, `scale [B]`), rotations unwrapped in
    time. One compiled call per batch shape (eagerly, the unwrap's scan compiled anew on every
    call: 0.15 s an execution)."""

    def one(p, sh, sc):
        def cam(x):
            return jnp.clip((x - 0.5) * sc + 0.5 + sh.astype(x.dtype), 0.0, 1.0)

        box = cam(p.object_box.reshape(-1, 2, 2)).reshape(-1, 4)
        return p.replace(
            keypoints_2d=cam(p.keypoints_2d),
            object_box=box,
            wrist_rot=unwrap_axis_angle(p.wrist_rot),
        )

    return jax.vmap(one)(priors, shift, scale)


def _layout_bytes(layout: scenes.Layout) -> bytes:
    return b"".join(np.asarray(x).tobytes() for x in jax.tree.leaves(layout))


def _id_int(execution_id: str) -> int:
    """A 31-bit integer of an execution id (stable across processes, unlike `hash`)."""
    return int.from_bytes(hashlib.sha256(execution_id.encode()).digest()[:4], "little") & 0x7FFFFFFF


def _on_host(method):
    """Runs `method` with JAX's default device the host CPU. The simulated robot stands where
    the real arm does, beside the host, and its work is many small sequential programs per
    execution (the start IK, the safety checks' kinematics, the controller's and observer's
    scans, one execution at a time): on an accelerator each is a chain of kernel launches
    slower than the CPU runs it. Its results are uncommitted arrays, so the host's programs
    on the accelerator take them as inputs."""

    @functools.wraps(method)
    def on_host(self, *args, **kwargs):
        with jax.default_device(jax.devices("cpu")[0]):
            return method(self, *args, **kwargs)

    return on_host


SCENE, DELAY = 0, 1  # the adapter's two streams: the perturbed scene, the actuation delays


def _scene_key(layout: scenes.Layout, seed: int, stream: int = SCENE) -> jax.Array:
    """A key that depends only on the scene (its layout values), the adapter seed and which of
    the adapter's streams (`SCENE`, `DELAY`) it is for."""
    leaves = [np.asarray(x, np.float64).round(6).tobytes() for x in jax.tree.leaves(layout)]
    digest = hashlib.sha256(b"".join(leaves)).digest()
    key = jax.random.fold_in(jax.random.PRNGKey(seed), stream)
    return jax.random.fold_in(key, int.from_bytes(digest[:4], "little") & 0x7FFFFFFF)


@dataclasses.dataclass
class SimRobot(AdapterBase):
    """Simulated RM65 + hand (MuJoCo C) with perturbed physics and calibration.

    Args:
      task: task name (the scene).
      substeps: physics steps (4 ms) per trajectory row.
      seed: perturbation seed.
      object_sigma: std of the object position error, metres (x and y).
      max_delay_steps: largest actuation delay, physics steps.
      camera_shift, camera_scale: image-space calibration error bounds.
      perturb: False gives the unperturbed twin of the MJX rollout.
    """

    task: str
    substeps: int = 10
    seed: int = 0
    object_sigma: float = 0.006
    max_delay_steps: int = 3
    camera_shift: float = 0.01
    camera_scale: float = 0.02
    perturb: bool = True
    stream_period_s: float = 0.02

    def __post_init__(self):
        scenes.check_task(self.task)
        self.safety = SafetyConfig(dt=self.stream_period_s)
        # Pure functions of their keys, memoised: the perturbed scene of a layout (every
        # execution of a trial shares it) and the safety report of a (trajectory, start),
        # which the host asks for when it selects candidates and again when it executes one.
        self._scenes: dict = {}
        self._reports: dict = {}

    def connect(self) -> None:
        scenes.mj_model(self.task)  # builds (and caches) the model

    @_on_host
    def validate(self, traj, confidence=None, start_q=None):
        """Shared safety checks on the trajectory as the real arm would stream it (resampled to
        the controller period `stream_period_s`, as `RealmanRM65` does), warm-started where the
        simulated arm starts: `start_q`, the joints the plan was built from
        (`adapt.feasible.feasible_plan_and_start`, checked to be an IK solution of frame 0), or
        without it the IK of the first frame on the branch the controller follows the
        trajectory best (`control.start_joints`; the home configuration alone, or the branch
        fitting frame 0 best, can be one from which the arm cannot follow the rest)."""
        return self._checked(traj, confidence, start_q)[0]

    def _checked(self, traj, confidence, start_q) -> tuple[SafetyReport, np.ndarray | None]:
        traj = np.asarray(traj, np.float64)
        sq = None if start_q is None else np.asarray(start_q, np.float32)
        key = (traj.shape, traj.tobytes(), None if sq is None else sq.tobytes(), confidence)
        if key not in self._reports:
            if len(self._reports) >= 4096:  # bounded: a long run does not grow without end
                self._reports.clear()
            self._reports[key] = self._check(traj, confidence, start_q)
        return self._reports[key]

    def _check(self, traj, confidence, start_q) -> tuple[SafetyReport, np.ndarray | None]:
        if not well_formed(traj):  # names the problem
            return check_trajectory(traj, self.safety, confidence=confidence), None
        dt = self.substeps * sim_model.TIMESTEP
        if start_q is None:
            q0, why = np.asarray(_start_ik(jnp.asarray(traj, jnp.float32), dt)), None
        else:
            q0, why = resolve_start(traj, dt, start_q)
        stream = resample(traj, dt, self.stream_period_s)
        cfg = dataclasses.replace(self.safety, start_q=tuple(float(x) for x in np.asarray(q0)))
        report = check_trajectory(stream, cfg, confidence=confidence)
        if why is not None:
            report = SafetyReport(False, [why, *report.reasons], report.joints, report.info)
        return report, np.asarray(q0, np.float32)

    @_on_host
    def true_scene(self, layout: scenes.Layout):
        """The perturbed scene: `(layout, mj_model, camera (shift [2], scale))`, built once per
        layout (the model is only read by the rollouts)."""
        k = _layout_bytes(layout)
        if k not in self._scenes:
            if len(self._scenes) >= 64:
                self._scenes.clear()
            self._scenes[k] = self._true_scene(layout)
        return self._scenes[k]

    def _true_scene(self, layout: scenes.Layout):
        key = _scene_key(layout, self.seed, SCENE)
        k_obj, k_dr, k_cam, k_sc = jax.random.split(key, 4)
        if not self.perturb:
            laid, _ = scenes.apply_layout(self.task, scenes.mjx_model(self.task), layout)
            return layout, scenes.to_mj_model(self.task, laid), (np.zeros(2), 1.0)
        d = jax.random.normal(k_obj, (2,)) * self.object_sigma
        true = layout.replace(
            target=layout.target.at[:2].add(d),
            marks=layout.marks + d[None, :],
        )
        laid, _ = scenes.apply_layout(self.task, scenes.mjx_model(self.task), true)
        laid = randomize.randomize(laid, k_dr)
        mj = scenes.to_mj_model(self.task, laid, fields=scenes.LAYOUT_FIELDS + DR_FIELDS)
        shift = (
            np.asarray(jax.random.uniform(k_cam, (2,), minval=-1.0, maxval=1.0)) * self.camera_shift
        )
        scale = (
            1.0 + float(jax.random.uniform(k_sc, (), minval=-1.0, maxval=1.0)) * self.camera_scale
        )
        return true, mj, (shift, scale)

    def execute(
        self,
        traj,
        layout: scenes.Layout | None = None,
        *,
        confidence=None,
        start_q=None,
        execution_id: str | None = None,
    ) -> Execution:
        """Validates, then executes `traj [steps, 7]` in the perturbed scene of `layout`, the
        arm starting at `start_q` (see `validate`); the actuation delay is drawn from
        `(seed, layout, execution_id)` (required when perturbed). A batch of one of
        `execute_batch`."""
        req = ExecutionRequest(traj, layout, confidence, start_q, execution_id)
        (out,) = self.execute_batch([req])
        if isinstance(out, SafetyError):
            raise out
        return out

    @_on_host
    def execute_batch(self, requests):
        """Executes `ExecutionRequest`s together: each is validated, the accepted ones roll out
        in one threaded MuJoCo C call (`rollout_c_batch`, each in its own perturbed scene with
        its own delay), and the results come back in order: an `Execution`, or the
        `SafetyError` a refused trajectory gets. Returns a list (an iterable, as
        `AdapterBase.execute_batch`).

        The jitted controller and observer run on each execution alone (`segments` of one):
        XLA's vectorised code can round a row differently in batches of different sizes, and
        an execution's result must not depend on what it was batched with (a resumed run
        executes only what the log lacks; the trials advanced together batch other trials'
        executions with it). Only the physics, where rows never interact, is batched."""
        out: list = [None] * len(requests)
        todo = []
        for i, r in enumerate(requests):
            if r.layout is None:
                raise ValueError("SimRobot.execute: layout is required (the scene to simulate)")
            if self.perturb and r.execution_id is None:
                raise ValueError(
                    "SimRobot.execute: execution_id is required (it keys the actuation delay)"
                )
            report, q0 = self._checked(r.traj, r.confidence, r.start_q)
            if not report.ok:
                out[i] = SafetyError(
                    f"trajectory rejected before execution: {'; '.join(report.reasons)}"
                )
            else:
                todo.append((i, r, q0))
        if not todo:
            return out
        t0 = time.time()
        scenes_, delays = [], []
        for _, r, _ in todo:
            scenes_.append(self.true_scene(r.layout))
            delay = 0
            if self.perturb:
                k = jax.random.fold_in(
                    _scene_key(r.layout, self.seed, DELAY), _id_int(r.execution_id)
                )
                delay = int(jax.random.randint(k, (), 0, self.max_delay_steps + 1))
            delays.append(delay)
        stack = lambda xs: jax.tree.map(lambda *x: jnp.stack(x), *xs)  # noqa: E731
        res = rollout_c_batch(
            self.task,
            stack([true for true, _, _ in scenes_]),
            np.stack([np.asarray(r.traj, np.float32) for _, r, _ in todo]),
            self.substeps,
            q0s=np.stack([q0 for _, _, q0 in todo]),
            models=[mj for _, mj, _ in scenes_],
            ctrl_delays=delays,
            cams=stack([camera.recording_camera(r.layout) for _, r, _ in todo]),
            segments=[1] * len(todo),
        )
        shift = jnp.asarray(np.stack([sh for _, _, (sh, _) in scenes_]), jnp.float32)
        scale = jnp.asarray([sc for _, _, (_, sc) in scenes_], jnp.float32)
        priors = [
            _recorded(
                jax.tree.map(lambda x, b=b: x[b : b + 1], res.priors),
                shift[b : b + 1],
                scale[b : b + 1],
            )
            for b in range(len(todo))
        ]
        success, progress = np.asarray(res.success), np.asarray(res.progress)
        track_err = np.asarray(res.track_err)
        seconds = (time.time() - t0) / len(todo)
        for b, (i, _, _) in enumerate(todo):
            info = {
                "delay_steps": delays[b],
                "seconds": seconds,
                "batch": len(todo),
                "final_progress": float(progress[b, -1]),
                "max_track_err_rad": float(track_err[b].max()),
            }
            row = jax.tree.map(lambda x: x[0], priors[b])
            out[i] = Execution(priors=row, success=bool(success[b]), info=info)
        return out

    def stop(self) -> None:  # nothing moves between calls
        return None

    def close(self) -> None:
        return None
