"""Realman RM65 + Inspire hand adapter over Realman's official Python SDK (`Robotic_Arm`).
About 490 lines because the frame conversions, the link and reconnect policy, the streaming
loop and the recorded priors of one controller read best in one place.

Frames. Trajectories are in the anchor frame (robot origin, `cia_jax/kinematics/rm65.py`); the
controller takes flange poses `[x, y, z, rx, ry, rz]` (metres, radians, Realman's fixed-axis
X-Y-Z euler, R = Rz Ry Rx) in `base_link`, with the work frame "World" (the base) and the
tool frame "Arm_Tip" (the flange), both checked to be identity at `connect`. Conversion:
`R_bf = B^T R_tcp`, `p_bf = B^T (p_tcp - b) - R_bf t` with the mount `(b, B)` and the TCP
offset `t` of `rm65`.

Execution of one trajectory (`execute`):
1. resample to the controller period when `traj_dt` differs (linear position, geodesic
   rotation, nearest gripper), then the shared safety checks (`safety.check_trajectory`) with
   the IK started from the plan's carried start joints (`start_q`, checked to solve frame 0)
   or, without them, the trajectory's start branch (`safety.start_branch`: the IK solution of
   frame 0 the controller can follow the whole trajectory from, by the planner's rule with
   the arm's current joints as the first seed); a refused trajectory sends nothing;
2. hand to the first gripper state (`rm_set_hand_angle`; skipped in dry run, where only the
   arm is simulated by the controller), then a planned joint move to that solution of frame
   0 (`rm_movej`, blocking, bounded);
3. per frame, every `period_s`: `rm_movep_canfd` (pass-through, no reply), the hand only when
   the binary gripper state changes, then `rm_get_current_arm_state` to record the executed
   pose;
4. any fault (non-zero return code, arm error code, exception, frame later than `max_lag_s`)
   sends `rm_set_arm_stop()` (and, when the SDK link is broken, the same command over a fresh
   socket), then raises `ControllerFault` (a `SafetyError`): nothing else is sent for that
   trajectory, and the host records the execution as failed with the reason.

Reconnect policy. A half-streamed trajectory is never resumed. A state read that fails (the
one `validate` and `execute` make before anything moves, e.g. after a dropped link) closes the
SDK handle and connects afresh, up to `reconnect_attempts` times `reconnect_wait_s` apart; the
next execution then starts over from its approach move. A controller that stays unreachable,
or that reports an arm error state before any motion, raises `ControllerUnavailable` naming
the address and the SDK's return code: nothing is executed or recorded, and the run can resume
once the arm is back.

Recorded robot priors: wrist_pos / wrist_rot from the reported flange pose converted back to
the anchor-frame tcp; keypoints_2d the tcp projected by the recording camera, the calibrated
external camera that films the arm from in front as the human videos are filmed (`camera`, a
`priors.camera.PinholeCamera`, from `priors.camera.from_calibration` of the pose and
intrinsics in the run config); without one, the scene's nominal recording camera
(`sim.camera.recording_camera(layout)`, the one the simulator films with; `info["camera"]`
says which). It is the same projection (`sim.camera.project`) as the simulator's; the
controller never reads it. Contact is the binary gripper command. The object box is unknown
on the real arm: it comes from `box_fn(frame, tcp_pos)` (a user detector) when given, else the
box of the layout's target (`layout.target`, cube of half-size `layout.half`, at least 3 cm)
projected by the same camera, else zeros (and `info["object_box"] = "none"`).

SDK quirks found against the fake controller (`fake_controller.py`): `rm_set_timeout` is
global and must precede `rm_create_robot_arm` (its handshake asks 11 queries); `movep_canfd`
gets no reply, so a dropped link shows first as -1 from the next send; blocking `rm_movej`
in single-thread mode takes the timeout in seconds as `block`; the arrival report needs the
`trajectory_connect` key; `set_arm_run_mode` answers `{"mode": true}`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import socket
import time
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from cia_jax.hardware.base import (
    AdapterBase,
    ControllerFault,
    ControllerUnavailable,
    Execution,
    SafetyError,
    SafetyReport,
)
from cia_jax.hardware.safety import SafetyConfig, check_trajectory, resolve_start, well_formed
from cia_jax.kinematics import rm65, rotations
from cia_jax.priors.camera import PinholeCamera
from cia_jax.priors.format import Priors
from cia_jax.sim import camera

log = logging.getLogger(__name__)
_B = np.asarray(rm65.BASE_ROT_IN_ORIGIN, float)
_b = np.asarray(rm65.BASE_POS_IN_ORIGIN, float)
_t = np.asarray(rm65.TCP_IN_FLANGE, float)
HAND_OPEN = (1000, 1000, 1000, 1000, 1000, 1000)  # Inspire: 1000 extended, 0 fully bent
HAND_CLOSED = (0, 0, 0, 0, 0, 1000)  # fingers and thumb bent, thumb rotated across the palm
THREAD_MODES = {"single": 0, "dual": 1, "triple": 2}
# SDK return codes of a broken link: send failed, receive failed / timed out, parse failed,
# single-thread timeout (1, "refused", is an answer: the link is fine).
LINK_CODES = (-1, -2, -3, -5)


def _import_sdk():
    try:
        from Robotic_Arm import rm_robot_interface as sdk
    except ImportError as e:
        raise ImportError(
            "RealmanRM65 needs Realman's SDK: pip install 'cia-jax[hardware]' (robotic-arm)"
        ) from e
    return sdk


# --- frames (numpy float64, with the formulas of `cia_jax.kinematics.rotations`) --------------

_aa_to_mat = functools.partial(rotations.axis_angle_to_matrix, xp=np)
_mat_to_aa = functools.partial(rotations.matrix_to_axis_angle, xp=np)


def anchor_to_flange_pose(pos: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """Anchor-frame tcp `(pos [3] m, rotvec [3])` to the controller's flange pose `[6]` in base."""
    r_bf = _B.T @ _aa_to_mat(np.asarray(rotvec, float))
    p_bf = _B.T @ (np.asarray(pos, float) - _b) - r_bf @ _t
    return np.concatenate([p_bf, rotations.matrix_to_euler_xyz(r_bf, xp=np)])


def flange_pose_to_anchor(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Controller flange pose `[6]` in base to the anchor-frame tcp `(pos [3], rotvec [3])`."""
    pose = np.asarray(pose, float)
    r_bf = rotations.euler_xyz_to_matrix(pose[3:], xp=np)
    pos = _b + _B @ (pose[:3] + r_bf @ _t)
    return pos, _mat_to_aa(_B @ r_bf)


def resample(traj: np.ndarray, src_dt: float, dst_dt: float) -> np.ndarray:
    """Resamples `traj [T, 7]` from period `src_dt` to `dst_dt` (seconds) over the same duration.

    Position: linear; rotation: geodesic between neighbouring frames; gripper: nearest frame.
    """
    traj = np.asarray(traj, float)
    duration = (traj.shape[0] - 1) * src_dt
    t = np.arange(int(np.floor(duration / dst_dt + 1e-9)) + 1) * dst_dt / src_dt
    i = np.minimum(np.floor(t).astype(int), traj.shape[0] - 2)
    w = (t - i)[:, None]
    out = np.empty((t.shape[0], 7))
    out[:, :3] = (1 - w) * traj[i, :3] + w * traj[i + 1, :3]
    ra = _aa_to_mat(traj[i, 3:6])  # every frame at once: [N, 3, 3] (a loop over frames
    rel = _mat_to_aa(np.swapaxes(ra, -1, -2) @ _aa_to_mat(traj[i + 1, 3:6]))  # cost 0.1 s)
    out[:, 3:6] = _mat_to_aa(ra @ _aa_to_mat(w * rel))
    out[:, 6] = traj[np.round(t).astype(int), 6]
    return out


def _code(e) -> int:
    """The SDK reports arm error codes as decimal strings ('0', '4097'); accept hex too."""
    s = str(e).strip()
    return int(s, 16) if s.lower().startswith("0x") else int(s)


# --- the adapter -------------------------------------------------------------------------------


class RealmanRM65(AdapterBase):
    """Streams anchor-frame trajectories to a Realman RM65 (+ Inspire hand) through its SDK.

    Args:
      ip, port: controller address (factory default 192.168.1.18:8080).
      dry_run: put the controller in its simulation mode (`rm_set_arm_run_mode(0)`) and leave
        the hand alone; otherwise real mode (1).
      period_s: streaming period, seconds (older controllers manage about 20 ms).
      traj_dt: seconds between frames of the trajectories given to `execute` (None: period_s).
      safety: limits (its `dt` and `start_q` are replaced by `period_s` and the trajectory's start).
      follow: `rm_movep_canfd` high-follow (needs period_s <= 10 ms).
      timeout_ms: SDK reply timeout (global to the SDK).
      thread_mode: "single" (bounded blocking calls; default), "dual" or "triple".
      approach_speed: percent of maximum speed for the planned move to frame 0.
      approach_timeout_s: bound on that move.
      max_lag_s: a frame sent later than this after its time is a fault.
      hand_open, hand_closed: the 6 Inspire angles (0-1000) for gripper states 0 and 1.
      box_fn: optional object detector `(frame, tcp_pos [3]) -> box [4]` for the priors.
      camera: the calibrated recording camera (`priors.camera.from_calibration`); None: the
        scene's nominal recording camera (`sim.camera.recording_camera(layout)`).
      log_level: SDK log level (0 debug .. 3 error).
      reconnect_attempts: fresh connections tried when the controller stops answering.
      reconnect_wait_s: seconds between them.
    """

    def __init__(
        self,
        ip: str = "192.168.1.18",
        port: int = 8080,
        dry_run: bool = False,
        period_s: float = 0.02,
        traj_dt: float | None = None,
        safety: SafetyConfig | None = None,
        follow: bool = False,
        timeout_ms: int = 500,
        thread_mode: str = "single",
        approach_speed: int = 10,
        approach_timeout_s: int = 30,
        max_lag_s: float = 0.1,
        hand_open=HAND_OPEN,
        hand_closed=HAND_CLOSED,
        box_fn: Callable[[int, np.ndarray], np.ndarray] | None = None,
        camera: PinholeCamera | None = None,
        log_level: int = 3,
        reconnect_attempts: int = 3,
        reconnect_wait_s: float = 1.0,
    ):
        if thread_mode not in THREAD_MODES:
            raise ValueError(f"thread_mode '{thread_mode}'; valid: {', '.join(THREAD_MODES)}")
        self.ip, self.port, self.dry_run = ip, port, dry_run
        self.period_s, self.traj_dt = period_s, traj_dt
        self.safety = safety or SafetyConfig()
        self.follow, self.timeout_ms, self.thread_mode = follow, timeout_ms, thread_mode
        self.approach_speed, self.approach_timeout_s = approach_speed, approach_timeout_s
        self.max_lag_s = max_lag_s
        self.hand_open, self.hand_closed = list(hand_open), list(hand_closed)
        self.box_fn, self.log_level, self.camera = box_fn, log_level, camera
        self.reconnect_attempts, self.reconnect_wait_s = reconnect_attempts, reconnect_wait_s
        self._arm = None

    @property
    def address(self) -> str:
        return f"{self.ip}:{self.port}"

    # --- link ------------------------------------------------------------------------------

    def _check(self, code: int, call: str) -> None:
        if code != 0:
            raise SafetyError(f"RealmanRM65: {call} returned {code}")

    def _link_check(self, code: int, call: str) -> None:
        """`_check`, except that a broken-link code is `ControllerUnavailable`."""
        if code in LINK_CODES:
            raise ControllerUnavailable(
                f"RealmanRM65: controller {self.address}: {call} returned {code}",
                self.address,
                code,
            )
        self._check(code, call)

    def connect(self) -> None:
        """Connects, sets the run mode, checks work/tool frames are identity (else refuses)."""
        if self._arm is not None:
            return
        sdk = _import_sdk()
        arm = sdk.RoboticArm(sdk.rm_thread_mode_e(THREAD_MODES[self.thread_mode]))
        arm.rm_set_timeout(self.timeout_ms)
        handle = arm.rm_create_robot_arm(self.ip, self.port, level=self.log_level)
        if handle.id == -1:
            arm.rm_delete_robot_arm()
            raise ControllerUnavailable(
                f"RealmanRM65: cannot connect to {self.address} (rm_create_robot_arm returned "
                f"handle -1)",
                self.address,
                -1,
            )
        self._arm = arm
        try:
            self._link_check(
                arm.rm_set_arm_run_mode(0 if self.dry_run else 1), "rm_set_arm_run_mode"
            )
            for call in ("rm_get_current_work_frame", "rm_get_current_tool_frame"):
                code, frame = getattr(arm, call)()
                self._link_check(code, call)
                if np.any(np.abs(np.asarray(frame["pose"], float)) > 1e-6):
                    raise SafetyError(
                        f"RealmanRM65: {call} is '{frame.get('name', '?')}' with pose "
                        f"{list(frame['pose'])}; the adapter needs the base and the flange"
                    )
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        if self._arm is not None:
            self._arm.rm_delete_robot_arm()
            self._arm = None

    def _read_state(self) -> tuple[int, dict]:
        try:
            return self._arm.rm_get_current_arm_state()
        except Exception as e:  # noqa: BLE001 - an SDK exception is a failed read
            log.error("RealmanRM65: rm_get_current_arm_state raised %s", e)
            return -1, {}

    def _reconnect(self, code: int) -> tuple[int, dict]:
        """Fresh connections until a state read answers; `ControllerUnavailable` otherwise."""
        for attempt in range(1, self.reconnect_attempts + 1):
            log.warning(
                "RealmanRM65: %s: state read returned %s; reconnecting (%d of %d)",
                self.address,
                code,
                attempt,
                self.reconnect_attempts,
            )
            self.close()
            try:
                self.connect()
            except ControllerUnavailable as e:
                code = e.code
            except SafetyError as e:  # answers, but refuses (run mode, frames): not ready to move
                raise ControllerUnavailable(str(e), self.address, None) from e
            else:
                code, state = self._read_state()
                if code == 0:
                    return code, state
            time.sleep(self.reconnect_wait_s)
        raise ControllerUnavailable(
            f"RealmanRM65: controller {self.address} unreachable: rm_get_current_arm_state "
            f"returned {code} after {self.reconnect_attempts} reconnects",
            self.address,
            code,
        )

    def current_joints(self) -> np.ndarray:
        """`[6]` current joints, radians, of an arm ready to move. A failed read reconnects
        (see the module docstring); raises `ControllerUnavailable` if the controller stays
        unreachable or reports arm error codes (nothing has moved)."""
        if self._arm is None:
            raise ControllerUnavailable(
                f"RealmanRM65: not connected to {self.address}", self.address
            )
        code, state = self._read_state()
        if code != 0:
            code, state = self._reconnect(code)
        errs = [_code(e) for e in state["err"]["err"]]
        if any(errs):
            raise ControllerUnavailable(
                f"RealmanRM65: controller {self.address} reports arm error codes {errs} before "
                f"any motion; clear them (rm_clear_system_err) and run again",
                self.address,
                0,
            )
        return np.deg2rad(np.asarray(state["joint"][:6], float))

    def stop(self) -> None:
        """`rm_set_arm_stop()`; if the SDK link fails, the same command over a fresh socket."""
        code = None
        if self._arm is not None:
            try:
                code = self._arm.rm_set_arm_stop()
            except Exception as e:  # noqa: BLE001 - stopping must not raise
                log.error("RealmanRM65: rm_set_arm_stop raised %s", e)
        if code == 0:
            log.warning("RealmanRM65: arm stopped (rm_set_arm_stop)")
            return
        log.error("RealmanRM65: rm_set_arm_stop returned %s; sending set_arm_stop directly", code)
        try:
            with socket.create_connection((self.ip, self.port), timeout=1.0) as s:
                s.settimeout(1.0)
                s.sendall(b'{"command":"set_arm_stop"}\r\n')
                reply = s.recv(4096).split(b"\r\n")[0]
                ok = json.loads(reply).get("arm_stop") is True
                (log.warning if ok else log.error)("RealmanRM65: direct set_arm_stop -> %s", reply)
        except (OSError, ValueError) as e:
            log.error("RealmanRM65: direct set_arm_stop failed: %s", e)

    # --- trajectories ----------------------------------------------------------------------

    def _prepare(self, traj) -> np.ndarray:
        traj = np.asarray(traj, float)
        if self.traj_dt is not None and abs(self.traj_dt - self.period_s) > 1e-12:
            if traj.ndim == 2 and traj.shape[1] == 7 and np.all(np.isfinite(traj)):
                traj = resample(traj, self.traj_dt, self.period_s)
        return traj

    def validate(self, traj, confidence: float | None = None, start_q=None) -> SafetyReport:
        """Safety checks at the controller period, from the trajectory's start: `start_q`, the
        joints the plan was built from (`adapt.feasible.feasible_plan_and_start`; checked to be
        an IK solution of frame 0 within the limits), or without it the start branch
        (`safety.start_branch`: the IK solution of frame 0 the controller can follow the whole
        trajectory from, by the same rule as the planner and the simulated robot, the current
        joints first among the seeds); the approach `rm_movej` goes there."""
        return self._validate_prepared(self._prepare(traj), confidence, start_q)

    def _validate_prepared(
        self, traj: np.ndarray, confidence: float | None, start_q=None
    ) -> SafetyReport:
        # Connected, the arm's state is read first (a controller that does not answer refuses
        # the plan before any planning); without a carried start its joints are the first seed
        # of the start-branch search, and the report says how far the approach `rm_movej`
        # travels from them to the start.
        current = self.current_joints() if self._arm is not None else None
        start, why = self.safety.start_q, None
        if well_formed(traj):
            start, why = resolve_start(traj, self.period_s, start_q, current)
        cfg = dataclasses.replace(self.safety, dt=self.period_s, start_q=tuple(map(float, start)))
        report = check_trajectory(traj, cfg, confidence)
        if current is not None and report.joints.shape[0]:
            report.info["approach_max_joint_rad"] = float(np.abs(report.joints[0] - current).max())
        if why is not None:
            report = SafetyReport(False, [why, *report.reasons], report.joints, report.info)
        return report

    def _hand(self, closed: bool) -> None:
        if not self.dry_run:
            angles = self.hand_closed if closed else self.hand_open
            self._check(self._arm.rm_set_hand_angle(angles, False, 1), "rm_set_hand_angle")

    def execute(
        self,
        traj,
        layout=None,
        *,
        confidence: float | None = None,
        start_q=None,
        execution_id: str | None = None,
    ) -> Execution:
        """Validates, then streams `traj [steps, 7]` from `start_q` (see `validate`); see the
        module docstring for the sequence. `execution_id` (the log record's id) goes to `info`;
        nothing here is random."""
        if self._arm is None:
            raise ControllerUnavailable(
                f"RealmanRM65: not connected to {self.address} (call connect() or use `with`)",
                self.address,
            )
        t_validate = time.perf_counter()
        traj = self._prepare(traj)
        report = self._validate_prepared(traj, confidence, start_q)
        t_validate = time.perf_counter() - t_validate
        if not report.ok:
            log.warning("RealmanRM65: trajectory refused: %s", "; ".join(report.reasons))
            report.raise_if_failed()
        steps = traj.shape[0]
        grip = traj[:, 6] >= 0.5
        poses, lags = np.zeros((steps, 6)), np.zeros(steps)
        frame = -1
        t_wall = time.time()
        try:
            self._hand(bool(grip[0]))
            q0 = np.rad2deg(report.joints[0]).tolist()
            code = self._arm.rm_movej(q0, self.approach_speed, 0, 0, self.approach_timeout_s)
            self._check(code, "rm_movej (approach to frame 0)")
            t0 = time.monotonic()
            for frame in range(steps):
                due = t0 + frame * self.period_s
                now = time.monotonic()
                if now < due:
                    time.sleep(due - now)
                lags[frame] = time.monotonic() - due
                if lags[frame] > self.max_lag_s:
                    raise SafetyError(
                        f"RealmanRM65: frame {frame} {lags[frame] * 1e3:.0f} ms late (timeout)"
                    )
                pose = anchor_to_flange_pose(traj[frame, :3], traj[frame, 3:6])
                self._check(self._arm.rm_movep_canfd(pose.tolist(), self.follow), "rm_movep_canfd")
                if frame and grip[frame] != grip[frame - 1]:
                    self._hand(bool(grip[frame]))
                code, state = self._arm.rm_get_current_arm_state()
                self._check(code, "rm_get_current_arm_state")
                errs = [_code(e) for e in state["err"]["err"]]
                if any(errs):
                    raise SafetyError(f"RealmanRM65: arm error codes {errs}")
                poses[frame] = state["pose"][:6]
        except BaseException as e:
            self.stop()
            if isinstance(e, SafetyError):
                raise ControllerFault(f"{e} at frame {frame}; arm stopped") from e
            if not isinstance(e, Exception):  # KeyboardInterrupt, SystemExit: stopped, passed on
                raise
            raise ControllerFault(
                f"RealmanRM65: {type(e).__name__}: {e} at frame {frame}; arm stopped"
            ) from e
        priors, box_source, cam_source = self._record(poses, grip.astype(float), layout)
        info = {
            "t_start": t_wall,
            "t_end": time.time(),
            "frames": steps,
            "period_s": self.period_s,
            "max_lag_s": float(lags.max()),
            "dry_run": self.dry_run,
            "validate_s": t_validate,
            "safety": report.info,
        }
        info["duration_s"] = info["t_end"] - info["t_start"]
        info["object_box"], info["camera"] = box_source, cam_source
        if execution_id is not None:
            info["execution_id"] = execution_id
        return Execution(priors=priors, success=None, info=info)

    def recording_camera(self, layout) -> tuple[PinholeCamera, str]:
        """`(camera, source)`: the calibrated camera ("calibrated"), else the layout's nominal
        recording camera ("scene"), else the head camera ("head": no layout, no calibration)."""
        if self.camera is not None:
            return self.camera, "calibrated"
        if getattr(layout, "target", None) is not None:
            return camera.recording_camera(layout), "scene"
        return camera.head_camera(), "head"

    def _record(self, poses: np.ndarray, contact: np.ndarray, layout) -> tuple[Priors, str, str]:
        tcp = [flange_pose_to_anchor(p) for p in poses]
        pos = np.stack([t[0] for t in tcp]).astype(np.float32)
        rot = np.stack([t[1] for t in tcp]).astype(np.float32)
        cam, cam_source = self.recording_camera(layout)
        kp = np.asarray(camera.project(jnp.asarray(pos), cam))[:, None, :]
        steps = pos.shape[0]
        if self.box_fn is not None:
            box = np.stack([np.asarray(self.box_fn(i, pos[i]), np.float32) for i in range(steps)])
            source = "box_fn"
        elif getattr(layout, "target", None) is not None:
            half = max(float(getattr(layout, "half", 0.0)), 0.03)
            corners = np.asarray(layout.target, float) + half * np.array(
                [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
            )
            box = np.asarray(camera.box_of(jnp.asarray(corners, jnp.float32), cam))
            box = np.repeat(box[None], steps, 0)
            source = "layout"
        else:
            box, source = np.zeros((steps, 4)), "none"
        priors = Priors(
            wrist_pos=jnp.asarray(pos),
            wrist_rot=jnp.asarray(rot),
            keypoints_2d=jnp.asarray(kp, jnp.float32),
            contact=jnp.asarray(contact, jnp.float32),
            object_box=jnp.asarray(box, jnp.float32),
            mask=jnp.ones((steps,), bool),
        )
        return priors, source, cam_source
