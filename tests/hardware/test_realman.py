"""RM65 adapter with the REAL Realman SDK as client, against the loopback fake controller.

Network: 127.0.0.1 only (the fake binds an ephemeral loopback port).
"""

import json
import logging
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cia_jax.adapt import feasible
from cia_jax.hardware import safety
from cia_jax.hardware.base import Adapter, SafetyError
from cia_jax.hardware.fake_controller import FakeController
from cia_jax.hardware.realman import (
    HAND_CLOSED,
    HAND_OPEN,
    RealmanRM65,
    anchor_to_flange_pose,
    flange_pose_to_anchor,
    resample,
)
from cia_jax.kinematics import rm65, rotations
from cia_jax.priors.format import REQUIRED, validate_arrays
from cia_jax.sim import control, rollout
from tests.hardware.hw_fixtures import STEPS, safe_traj, spin_traj

pytest.importorskip("Robotic_Arm.rm_robot_interface")

HANDSHAKE = [
    "get_arm_software_info",
    "get_arm_current_trajectory",
    "get_realtime_push",
    "get_current_work_frame",
    "get_current_tool_frame",
    "get_install_pose",
    "get_joint_min_pos",
    "get_joint_max_pos",
    "get_joint_max_acc",
    "get_joint_max_speed",
    "get_DH_data",
]
CONNECT = HANDSHAKE + ["set_arm_run_mode", "get_current_work_frame", "get_current_tool_frame"]
MOTION = {"movej", "movep_canfd", "set_hand_angle", "movel", "movej_canfd"}
START_DEG = np.rad2deg(safety.DEFAULT_START_Q)


def _robot(fake, **kw):
    kw.setdefault("timeout_ms", 2000)  # generous: 2 shared, loaded cores
    kw.setdefault("max_lag_s", 5.0)  # a loaded CI machine must not trip the lag check
    return RealmanRM65("127.0.0.1", fake.port, **kw)


@pytest.mark.parametrize("thread_mode", ["single", "triple"])
def test_exact_command_sequence_and_recorded_priors(traj, thread_mode):
    with FakeController(joints_deg=START_DEG) as fake:
        robot = _robot(fake, thread_mode=thread_mode)
        assert isinstance(robot, Adapter)
        with robot:
            ex = robot.execute(traj)
        names = fake.names()
        frame = ["movep_canfd", "get_current_arm_state"]
        expected = (
            CONNECT
            + ["get_current_arm_state", "set_hand_angle", "movej"]
            + frame * 4
            + ["movep_canfd", "set_hand_angle", "get_current_arm_state"]
            + frame * 3
        )
        assert names == expected
        cmds = [c for c in fake.received if c["command"] != "get_current_arm_state"]
        assert [c["mode"] for c in cmds if c["command"] == "set_arm_run_mode"] == [1]
        hands = [c["hand_angle"] for c in cmds if c["command"] == "set_hand_angle"]
        assert hands == [list(HAND_OPEN), list(HAND_CLOSED)]
        assert all(c["block"] is False for c in cmds if c["command"] == "set_hand_angle")
        # movej goes to the IK solution of frame 0 (wire: 0.001 deg), here the start joints.
        movej = next(c for c in cmds if c["command"] == "movej")
        np.testing.assert_allclose(np.asarray(movej["joint"]) / 1e3, START_DEG, atol=0.05)
        # Every streamed pose is the frame's flange pose in base (wire: 1e-6 m, 0.001 rad).
        streamed = [c for c in cmds if c["command"] == "movep_canfd"]
        poses = [c["pose"] for c in streamed]
        assert len(poses) == STEPS and all(c["follow"] is False for c in streamed)
        for wire, frame_ in zip(poses, traj, strict=True):
            want = anchor_to_flange_pose(frame_[:3], frame_[3:6])
            np.testing.assert_allclose(np.asarray(wire[:3]) / 1e6, want[:3], atol=2e-6)
            np.testing.assert_allclose(np.asarray(wire[3:]) / 1e3, want[3:], atol=1e-3)
    # Recorded priors: the executed tcp (fake tracks perfectly) within wire quantisation.
    p = ex.priors
    np.testing.assert_allclose(np.asarray(p.wrist_pos), traj[:, :3], atol=3e-4)
    np.testing.assert_allclose(np.asarray(p.contact), traj[:, 6])
    assert p.keypoints_2d.shape == (STEPS, 1, 2) and p.object_box.shape == (STEPS, 4)
    assert ex.success is None and ex.info["frames"] == STEPS and ex.info["object_box"] == "none"
    assert all(np.all(np.isfinite(np.asarray(x))) for x in (p.wrist_pos, p.wrist_rot))
    arrays = {k: np.asarray(getattr(p, k)) for k in REQUIRED}
    assert validate_arrays(arrays, "<recorded>") == STEPS  # a valid priors file


def test_object_box_from_layout_or_detector(traj):
    layout = SimpleNamespace(target=np.array([0.38, -0.22, -0.06]), half=0.025)
    with FakeController(joints_deg=START_DEG) as fake:
        with _robot(fake, dry_run=True) as robot:
            ex = robot.execute(traj, layout=layout)
            box = np.asarray(ex.priors.object_box)
            assert ex.info["object_box"] == "layout" and np.all(box == box[0])
            assert (
                np.all((box >= 0) & (box <= 1)) and box[0, 2] > box[0, 0] and box[0, 3] > box[0, 1]
            )
            robot.box_fn = lambda i, tcp: np.array([0.1, 0.2, 0.3, 0.4]) + 0.01 * i
            ex = robot.execute(traj, layout=layout)
            assert ex.info["object_box"] == "box_fn"
            np.testing.assert_allclose(
                np.asarray(ex.priors.object_box)[3], [0.13, 0.23, 0.33, 0.43]
            )


def test_dry_run_uses_simulation_mode_and_leaves_hand(traj):
    with FakeController(joints_deg=START_DEG) as fake:
        with _robot(fake, dry_run=True) as robot:
            robot.execute(traj)
        assert fake.run_mode == 0 and "set_hand_angle" not in fake.names()
        assert fake.names().count("movep_canfd") == STEPS


def _assert_stopped_after_fault(fake, robot, traj, match):
    with pytest.raises(SafetyError, match=match):
        robot.execute(traj)
    names = fake.names()
    assert "set_arm_stop" in names
    assert names.index("set_arm_stop") > names.index("movej")
    return names


def test_no_reply_stops_and_raises(traj):
    # The 3rd state query (2nd streamed frame) gets no answer: SDK timeout -2.
    with FakeController(joints_deg=START_DEG, no_reply={"get_current_arm_state": 3}) as fake:
        with _robot(fake, timeout_ms=1000) as robot:
            names = _assert_stopped_after_fault(fake, robot, traj, "returned -2")
        assert names[-1] == "set_arm_stop" and names.count("movep_canfd") == 2


def test_error_reply_stops_and_raises(traj):
    # The hand refuses when it should close (frame 4): SDK code 1.
    with FakeController(joints_deg=START_DEG, error_reply={"set_hand_angle": 2}) as fake:
        with _robot(fake) as robot:
            names = _assert_stopped_after_fault(fake, robot, traj, "rm_set_hand_angle returned 1")
        assert names[-1] == "set_arm_stop" and names.count("movep_canfd") == 5


def test_arm_error_code_stops_and_raises(traj):
    with FakeController(joints_deg=START_DEG, error_reply={"get_current_arm_state": 4}) as fake:
        with _robot(fake) as robot:
            names = _assert_stopped_after_fault(fake, robot, traj, "error codes \\[4097\\]")
        assert names[-1] == "set_arm_stop"


def test_late_frame_stops_and_raises(traj):
    # Every state read takes 60 ms while frames are due every 20 ms: the lag passes 50 ms.
    with FakeController(joints_deg=START_DEG, delay_reply={"get_current_arm_state": 0.06}) as fake:
        with _robot(fake, max_lag_s=0.05) as robot:
            names = _assert_stopped_after_fault(fake, robot, traj, "late \\(timeout\\)")
        assert names[-1] == "set_arm_stop" and names.count("movep_canfd") < STEPS


def test_dropped_connection_stops_over_fresh_socket(traj, caplog):
    # Connection closed on the 4th motion command (movej + 3 streamed poses).
    with FakeController(joints_deg=START_DEG, drop_after_motion=4) as fake:
        with caplog.at_level(logging.WARNING, logger="cia_jax.hardware.realman"):
            with _robot(fake) as robot:
                with pytest.raises(SafetyError, match="returned -1|returned -2"):
                    robot.execute(traj)
        assert fake.names(conn=0).count("movep_canfd") == 3
        assert fake.names(conn=1) == ["set_arm_stop"]
        assert "direct set_arm_stop" in caplog.text


def _set(index, value):
    def make():
        t = safe_traj()
        t[index] = value
        return t

    return make


# case: (trajectory factory, adapter kwargs, execute confidence, expected reason)
UNSAFE = {
    "nan": (_set((3, 0), np.nan), {}, None, "non-finite"),
    "workspace": (_set((5, 2), 0.9), {}, None, "workspace"),
    "ik": (_set((slice(None), slice(0, 3)), [0.595, -0.59, -0.235]), {}, None, "IK infeasible"),
    "speed": (lambda: spin_traj(5.0), {}, None, "speed"),
    "jump": (lambda: spin_traj(12.0), {"period_s": 0.1}, None, "jumps"),
    "gripper": (_set((2, 6), -0.2), {}, None, "gripper"),
    "confidence": (safe_traj, {}, 0.9, "confidence"),
}


@pytest.mark.parametrize("case", sorted(UNSAFE))
def test_unsafe_rejected_before_any_motion(case, caplog):
    make, kw, confidence, match = UNSAFE[case]
    with FakeController(joints_deg=START_DEG) as fake:
        with caplog.at_level(logging.WARNING, logger="cia_jax.hardware.realman"):
            with _robot(fake, **kw) as robot:
                with pytest.raises(SafetyError, match=match):
                    robot.execute(make(), confidence=confidence)
        names = fake.names()
        assert names == CONNECT + ["get_current_arm_state"]  # the IK seed read, nothing else
        assert not MOTION & set(names)
        assert "refused" in caplog.text and match in caplog.text


def test_connect_failure_is_one_line():
    with FakeController(no_reply={"get_arm_software_info"}) as fake:
        with pytest.raises(ConnectionError, match="cannot connect to 127.0.0.1"):
            _robot(fake, timeout_ms=50).connect()


def test_nonidentity_tool_frame_refused():
    with FakeController(tool_frame_pose=(0, 0, 100000, 0, 0, 0)) as fake:
        with pytest.raises(SafetyError, match="rm_get_current_tool_frame"):
            _robot(fake).connect()


def test_frame_conversions_round_trip_and_match_fk():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = np.asarray(safety.DEFAULT_START_Q) + rng.uniform(-1.0, 1.0, 6)
        p_tcp, r_tcp = rm65.tcp_pose_in_origin(jnp.asarray(q, jnp.float32))
        p_fl, r_fl = rm65.flange_pose(jnp.asarray(q, jnp.float32))
        pose = anchor_to_flange_pose(
            np.asarray(p_tcp, float), rotations.matrix_to_axis_angle(np.asarray(r_tcp), np)
        )
        np.testing.assert_allclose(pose[:3], np.asarray(p_fl), atol=1e-5)
        # float32 FK in, float64 conversion: rotations agree to float32 round-off (~1e-4).
        r_pose = np.asarray(rotations.euler_xyz_to_matrix(jnp.asarray(pose[3:], jnp.float32)))
        np.testing.assert_allclose(r_pose, np.asarray(r_fl), atol=3e-4)
        back_p, back_r = flange_pose_to_anchor(pose)
        np.testing.assert_allclose(back_p, np.asarray(p_tcp), atol=1e-6)
    # Round trip in float64 on random poses (rotation angles up to pi).
    for _ in range(50):
        pos, rv = rng.uniform(-0.5, 0.5, 3), rng.normal(size=3)
        rv *= rng.uniform(0.0, np.pi - 1e-3) / np.linalg.norm(rv)
        back_p, back_r = flange_pose_to_anchor(anchor_to_flange_pose(pos, rv))
        np.testing.assert_allclose(back_p, pos, atol=1e-12)
        np.testing.assert_allclose(back_r, rv, atol=1e-8)


def test_resample_keeps_endpoints_and_duration():
    traj = safe_traj(steps=4, dx=0.03, close_at=2)
    traj[:, 3:6] = spin_traj(6.0, steps=4)[:, 3:6]
    out = resample(traj, 1 / 30, 0.02)
    assert out.shape == (6, 7)  # 0.1 s at 20 ms
    np.testing.assert_allclose(out[0], traj[0])
    np.testing.assert_allclose(out[-1, :3], traj[-1, :3], atol=1e-12)
    np.testing.assert_allclose(out[-1, 3:6], traj[-1, 3:6], atol=1e-9)
    np.testing.assert_allclose(np.diff(out[:, 0]), 0.01 * 0.02 / (1 / 30), atol=1e-12)
    assert set(out[:, 6]) == {0.0, 1.0}


def test_execute_resamples_to_controller_period():
    traj = safe_traj(steps=6, dx=0.01, close_at=3)  # 6 frames 28 ms apart = 0.14 s
    with FakeController(joints_deg=START_DEG) as fake:
        with _robot(fake, traj_dt=0.028, dry_run=True) as robot:
            ex = robot.execute(traj)
        assert fake.names().count("movep_canfd") == STEPS  # 0.14 s at 20 ms: 8 frames
    np.testing.assert_allclose(
        np.asarray(ex.priors.wrist_pos), resample(traj, 0.028, 0.02)[:, :3], atol=3e-4
    )


def test_approach_goes_to_the_branch_that_can_follow_the_trajectory():
    """The arm stands on the branch that fits frame 0 best but cannot follow the rest of a
    recorded grasp plan (tests/adapt/data, 80 ms rows): warm-starting the checks from the
    current joints refuses the plan, while the adapter's start branch passes it and `movej`
    goes there before anything is streamed."""
    data = Path(__file__).parents[1] / "adapt" / "data" / "grasp_trial2_generated.json"
    gen = jnp.asarray(json.loads(data.read_text())["generated"], jnp.float32)
    dt = 0.08
    plan = np.asarray(feasible.feasible_plans(gen[None], dt)[0])
    # The old rule's start: the frame-0 IK over the fixed seeds, ties to joint-limit slack.
    stand = np.asarray(control.pose_ik_multi(jnp.asarray(plan[0, :6]), rollout.ik_seeds(32)))
    stream = resample(plan, dt, 0.02)
    cfg = safety.SafetyConfig(start_q=tuple(map(float, stand)))
    naive = safety.check_trajectory(stream, cfg)
    with FakeController(joints_deg=np.rad2deg(stand)) as fake:
        robot = _robot(fake, traj_dt=dt)
        with robot:
            rep = robot.validate(plan)
            assert rep.ok, rep.reasons
            robot.execute(plan)
        movej = next(c for c in fake.received if c["command"] == "movej")
    target = np.deg2rad(np.asarray(movej["joint"]) / 1e3)
    np.testing.assert_allclose(target, rep.joints[0], atol=1e-4)
    assert np.abs(rep.joints[0] - stand).max() > 0.5  # another branch than the one it stood on
    assert not naive.ok, "the current-joints warm start should refuse this plan"


def test_recorded_priors_through_the_calibrated_recording_camera():
    """The real arm's keypoint and box are the simulator's projection (`sim.camera.project`)
    through the calibrated camera, else through the scene's nominal recording camera."""
    from cia_jax.priors.camera import from_calibration
    from cia_jax.sim import camera, scenes

    lay = scenes.sample_layout("grasp", jax.random.PRNGKey(4))
    qs = [np.asarray(safety.DEFAULT_START_Q) + d for d in (0.0, 0.1, 0.2)]
    poses = []
    for q in qs:
        p, r = rm65.tcp_pose_in_origin(jnp.asarray(q, jnp.float32))
        poses.append(
            anchor_to_flange_pose(
                np.asarray(p, float), rotations.matrix_to_axis_angle(np.asarray(r), np)
            )
        )
    poses, contact = np.stack(poses), np.zeros(3)
    eye = np.array([1.9, 0.2, 1.0])
    fwd = (np.asarray(lay.target) - eye) / np.linalg.norm(np.asarray(lay.target) - eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    cam = from_calibration(
        eye, np.stack([right, np.cross(fwd, right), fwd]), 600, 600, 320, 240, 640, 480
    )
    for given, source, ref_cam in (
        (cam, "calibrated", cam),
        (None, "scene", camera.recording_camera(lay)),
    ):
        arm = RealmanRM65(dry_run=True, camera=given)
        priors, box_source, cam_source = arm._record(poses, contact, lay)
        assert (box_source, cam_source) == ("layout", source)
        kp = camera.project(priors.wrist_pos, ref_cam)
        np.testing.assert_allclose(np.asarray(priors.keypoints_2d[:, 0]), np.asarray(kp), atol=1e-6)
        assert np.all(np.isfinite(np.asarray(priors.object_box)))
