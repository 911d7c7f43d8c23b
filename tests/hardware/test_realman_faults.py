"""Controller faults mid-execution, through the host loop: the RM65 adapter (the REAL Realman
SDK as client) against the loopback fake controller, driven by `TrialRunner.execute` with an
`ExecutionLog`, as `experiments.run --hardware realman` drives it.

Each fault (no reply, an error code, a dropped connection, an arm error state) ends the
execution with a stop and nothing else on the wire, records it as failed with the reason and
prints one line; what the next execution does is the reconnect policy: a fresh connection that
starts the next trajectory from its approach move (never the half-streamed one), or, for a
controller that stays unreachable or in error, `ControllerUnavailable` naming the address and
the SDK's return code, with nothing more recorded or sent. Network: 127.0.0.1 only.
"""

import json

import jax
import jax.numpy as jnp
import pytest

from cia_jax.adapt.host import AdaptConfig, Learned, TrialRunner
from cia_jax.adapt.log import ExecutionLog
from cia_jax.hardware.base import ControllerFault, ControllerUnavailable
from cia_jax.hardware.fake_controller import MOTION_COMMANDS, FakeController
from tests.hardware.hw_fixtures import STEPS, safe_traj
from tests.hardware.test_realman import START_DEG, _robot

pytest.importorskip("Robotic_Arm.rm_robot_interface")

MOTION = set(MOTION_COMMANDS) | {"set_hand_angle"}

# fault: (fake controller kwargs, the command (name, occurrence) that faults, recorded reason)
FAULTS = {
    "no_reply": (
        {"no_reply": {"get_current_arm_state": 3}},
        ("get_current_arm_state", 3),
        "rm_get_current_arm_state returned -2 at frame 1; arm stopped",
    ),
    "error_code": (
        {"error_reply": {"set_hand_angle": 2}},
        ("set_hand_angle", 2),
        "rm_set_hand_angle returned 1 at frame 4; arm stopped",
    ),
    "dropped": ({"drop_after_motion": 4}, ("movep_canfd", 3), "at frame 2; arm stopped"),
    "arm_error": (
        {"error_reply": {"get_current_arm_state": 4}},
        ("get_current_arm_state", 4),
        "arm error codes [4097] at frame 2; arm stopped",
    ),
}


def _runner(robot, log, lines):
    learned = Learned(
        iaa_params=None,
        iaa_config=None,
        gan_params=None,
        directions=jnp.eye(8)[:3],
        z_human=None,
        mask_human=None,
    )
    cfg = AdaptConfig(population=4, executions=2, elites=2)
    score = lambda p, key: jnp.zeros(p.wrist_pos.shape[0])  # no IAAformer here
    return TrialRunner(
        "grasp", learned, cfg, None, robot, None, log, lines.append, fitness_fn=score
    )


def _after(fake, name, occurrence):
    """Command names received after the `occurrence`-th `name` (1-based), on any connection."""
    seen = 0
    for i, c in enumerate(fake.received):
        seen += c["command"] == name
        if seen == occurrence:
            return [c["command"] for c in fake.received[i + 1 :]]
    raise AssertionError(f"{name} #{occurrence} never arrived: {fake.names()}")


def _execute(runner, rec_id):
    traj = safe_traj()
    return runner.execute(rec_id, "candidate", traj, None, jax.random.PRNGKey(0), {"trial": 0})


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_fault_stops_records_the_reason_and_the_next_execution_follows_the_policy(fault, tmp_path):
    kwargs, (name, occurrence), reason = FAULTS[fault]
    path = tmp_path / "executions.jsonl"
    lines = []
    with FakeController(joints_deg=START_DEG, **kwargs) as fake:
        robot = _robot(fake, timeout_ms=1000, reconnect_attempts=2, reconnect_wait_s=0.05)
        with robot:
            runner = _runner(robot, ExecutionLog(path), lines)
            rec = _execute(runner, "t000/i1/e000")
            assert _after(fake, name, occurrence) == ["set_arm_stop"]  # a stop, nothing else
            assert rec["success"] is False and rec["reward"] is None and rec["fault"] is True
            assert rec["rejected"].endswith(reason), rec["rejected"]
            assert lines == [
                f"  execution t000/i1/e000: controller fault, recorded as failed: {rec['rejected']}"
            ]
            assert [json.loads(x)["rejected"] for x in path.read_text().splitlines()] == [
                rec["rejected"]
            ]
            n_before = len(fake.received)
            if fault == "dropped":  # a fresh connection; the next trajectory from its approach move
                nxt = _execute(runner, "t000/i1/e001")
                assert nxt["rejected"] is None and nxt["reward"] == 0.0 and "fault" not in nxt
                later = [c["command"] for c in fake.received[n_before:]]
                assert [c for c in later if c in MOTION][:2] == ["set_hand_angle", "movej"]
                assert later.count("movep_canfd") == STEPS
            elif fault == "error_code":  # the hand keeps refusing: failed again, the run goes on
                nxt = _execute(runner, "t000/i1/e001")
                assert (
                    nxt["fault"] is True
                    and "rm_set_hand_angle returned 1 at frame -1" in nxt["rejected"]
                )
                later = [c["command"] for c in fake.received[n_before:]]
                assert later[-2:] == ["set_hand_angle", "set_arm_stop"] and "movej" not in later
            else:  # stays unreachable / in error: the run must end, nothing recorded or moved
                with pytest.raises(ControllerUnavailable) as e:
                    _execute(runner, "t000/i1/e001")
                assert e.value.address == f"127.0.0.1:{fake.port}"
                later = [c["command"] for c in fake.received[n_before:]]
                assert not MOTION & set(later), later
                assert len(path.read_text().splitlines()) == 1  # the log is intact
                if fault == "no_reply":
                    assert e.value.code == -2
                    assert str(e.value) == (
                        f"RealmanRM65: controller 127.0.0.1:{fake.port} unreachable: "
                        f"rm_get_current_arm_state returned -2 after 2 reconnects"
                    )
                else:
                    assert "reports arm error codes [4097] before any motion" in str(e.value)


def test_reconnect_never_resumes_a_half_streamed_trajectory(tmp_path):
    with FakeController(joints_deg=START_DEG, drop_after_motion=4) as fake:
        with _robot(fake, reconnect_attempts=2, reconnect_wait_s=0.05) as robot:
            with pytest.raises(ControllerFault, match="at frame 2; arm stopped"):
                robot.execute(safe_traj(), execution_id="t000/i1/e000")
            ex = robot.execute(safe_traj(), execution_id="t000/i1/e001")
        assert fake.names(conn=0).count("movep_canfd") == 3 and fake.names(conn=1) == [
            "set_arm_stop"
        ]
        again = [n for n in fake.names(conn=2) if n in MOTION]
        # from the start: hand, approach, every frame (the hand closes after frame 4's pose)
        assert (
            again
            == ["set_hand_angle", "movej"]
            + ["movep_canfd"] * 5
            + ["set_hand_angle"]
            + ["movep_canfd"] * 3
        )
    assert ex.info["execution_id"] == "t000/i1/e001" and ex.info["frames"] == STEPS


def test_failed_connect_names_the_address_and_the_sdk_code():
    with FakeController(no_reply={"get_arm_software_info"}) as fake:
        with pytest.raises(ControllerUnavailable) as e:
            _robot(fake, timeout_ms=50).connect()
    assert str(e.value) == (
        f"RealmanRM65: cannot connect to 127.0.0.1:{fake.port} (rm_create_robot_arm returned handle -1)"
    )
    assert e.value.code == -1 and e.value.address == f"127.0.0.1:{fake.port}"
