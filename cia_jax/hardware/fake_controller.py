"""A loopback stand-in for the Realman RM65 controller, speaking its JSON-over-TCP protocol.

Grown against the real SDK (`Robotic_Arm` 1.1.6): `rm_create_robot_arm` connects to it and
every call the RM65 adapter makes gets the reply shape the SDK parses. Commands are one JSON
object each, terminated by CRLF; the fake accepts LF too. Integer wire units: joints 0.001 deg,
positions 1e-6 m (0.001 mm), angles 0.001 rad.

What the SDK asks while connecting, in order (the fake answers each):
`get_arm_software_info, get_arm_current_trajectory, get_realtime_push, get_current_work_frame,
get_current_tool_frame, get_install_pose, get_joint_min_pos, get_joint_max_pos,
get_joint_max_acc, get_joint_max_speed, get_DH_data`.

Kinematic model (documented simplification): the arm tracks commands perfectly. `movej` sets
the joints and the reported pose becomes their flange pose (`rm65.flange_pose`); `movep_canfd`
sets the reported pose to the commanded flange pose and leaves the reported joints as they
were (the fake does no IK). `movep_canfd` gets no reply, as on the real controller.

Fault injection: `no_reply` (silently drop the answer) and `error_reply` (answer "false", or
a non-zero arm error code for `get_current_arm_state`), each a set of command names (fault on
every occurrence) or a mapping `{name: n}` (fault from the n-th occurrence on, 1-based);
`drop_after_motion=N` (close the connection on receiving the N-th motion command, 1-based;
later connections are served normally, as a controller accepts a new client);
`delay_reply={name: seconds}` (answer late, e.g. to trip the adapter's frame-lag check).

Bounded: listens on 127.0.0.1 only, an ephemeral port, daemon threads, at most
`max_connections` clients, and shuts itself down after `lifetime_s`.
"""

from __future__ import annotations

import json
import socket
import threading
import time

import jax.numpy as jnp
import numpy as np

from cia_jax.kinematics import rm65
from cia_jax.kinematics.rotations import matrix_to_euler_xyz

MOTION_COMMANDS = ("movej", "movel", "movej_p", "movep_canfd", "movej_canfd")
_DH_ROWS = [  # per joint: alpha (0.001 deg), a (1e-6 m), d (1e-6 m), offset (0.001 deg)
    [round(np.rad2deg(al) * 1e3), round(a * 1e6), round(d * 1e6), round(np.rad2deg(o) * 1e3)]
    for al, a, d, o in zip(rm65.DH_ALPHA, rm65.DH_A, rm65.DH_D, rm65.DH_OFFSET, strict=True)
]


def _flange_pose_wire(joints_mdeg) -> list[int]:
    q = jnp.asarray(np.deg2rad(np.asarray(joints_mdeg, float) / 1e3), jnp.float32)
    p, r = rm65.flange_pose(q)
    e = np.asarray(matrix_to_euler_xyz(r), float)
    return [round(v * 1e6) for v in np.asarray(p, float)] + [round(v * 1e3) for v in e]


class FakeController:
    """Loopback fake RM65 controller; records every command it receives.

    Attributes:
      port: the bound ephemeral port (after `start`).
      received: every command, in arrival order, as parsed dicts (each with `"_conn"`, the
        0-based connection index).
      joints_mdeg: current joints (0.001 deg), `pose_wire`: current flange pose (wire units).
      hand_angle: last hand command (6 values, 0-1000).
      run_mode: last `set_arm_run_mode` (0 simulation, 1 real; None if never set).
    """

    def __init__(
        self,
        joints_deg=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        *,
        no_reply=(),
        error_reply=(),
        drop_after_motion: int | None = None,
        delay_reply: dict[str, float] | None = None,
        movej_time_s: float = 0.01,
        lifetime_s: float = 60.0,
        max_connections: int = 4,
        work_frame_pose=(0, 0, 0, 0, 0, 0),
        tool_frame_pose=(0, 0, 0, 0, 0, 0),
    ):
        self.joints_mdeg = [round(v * 1e3) for v in joints_deg]
        self.pose_wire = _flange_pose_wire(self.joints_mdeg)
        as_map = lambda f: dict(f) if isinstance(f, dict) else {name: 1 for name in f}
        self.no_reply, self.error_reply = as_map(no_reply), as_map(error_reply)
        self.counts: dict[str, int] = {}
        self.drop_after_motion = drop_after_motion
        self.delay_reply = dict(delay_reply or {})
        self.movej_time_s = movej_time_s
        self.lifetime_s, self.max_connections = lifetime_s, max_connections
        self.work_frame_pose, self.tool_frame_pose = list(work_frame_pose), list(tool_frame_pose)
        self.received: list[dict] = []
        self.hand_angle: list[int] | None = None
        self.run_mode: int | None = None
        self.motion_count = 0
        self.port: int | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._server: socket.socket | None = None

    # --- lifecycle ---------------------------------------------------------------------------

    def start(self) -> FakeController:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(("127.0.0.1", 0))
        srv.listen(self.max_connections)
        srv.settimeout(0.05)
        self._server, self.port = srv, srv.getsockname()[1]
        self._deadline = time.monotonic() + self.lifetime_s
        t = threading.Thread(target=self._accept_loop, name="fake-rm65-accept", daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in list(self._threads):
            t.join(timeout=2.0)
        if self._server is not None:
            self._server.close()

    def __enter__(self) -> FakeController:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def names(self, conn: int | None = None) -> list[str]:
        """Command names received, in order (optionally from one connection only)."""
        with self._lock:
            return [c["command"] for c in self.received if conn is None or c["_conn"] == conn]

    # --- serving -----------------------------------------------------------------------------

    def _accept_loop(self) -> None:
        n = 0
        while not self._stop.is_set() and time.monotonic() < self._deadline:
            try:
                conn, _ = self._server.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            if n >= self.max_connections:
                conn.close()
                continue
            t = threading.Thread(target=self._serve, args=(conn, n), daemon=True)
            t.start()
            self._threads.append(t)
            n += 1
        self._stop.set()

    def _serve(self, conn: socket.socket, index: int) -> None:
        conn.settimeout(0.05)
        buf = b""
        try:
            while not self._stop.is_set() and time.monotonic() < self._deadline:
                try:
                    data = conn.recv(65536)
                except TimeoutError:
                    continue
                if not data:
                    return
                buf += data
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    line = line.strip()
                    if not line:
                        continue
                    try:
                        cmd = json.loads(line)
                    except json.JSONDecodeError:
                        cmd = {"command": "<unparsable>", "raw": line.decode(errors="replace")}
                    cmd["_conn"] = index
                    with self._lock:
                        self.received.append(cmd)
                    if not self._handle(conn, cmd):
                        return
        except OSError:
            return
        finally:
            conn.close()

    def _send(self, conn: socket.socket, msg: dict) -> None:
        conn.sendall((json.dumps(msg, separators=(",", ":")) + "\r\n").encode())

    def _handle(self, conn: socket.socket, cmd: dict) -> bool:
        """Answers one command; returns False to drop the connection."""
        name = cmd.get("command", "")
        if name in MOTION_COMMANDS:
            self.motion_count += 1
            if self.motion_count == self.drop_after_motion:  # once: later clients are served
                conn.shutdown(socket.SHUT_RDWR)
                return False
        n = self.counts[name] = self.counts.get(name, 0) + 1
        fail = n >= self.error_reply.get(name, float("inf"))
        replies = self._replies(name, cmd, fail)
        if n < self.no_reply.get(name, float("inf")):
            if replies and name in self.delay_reply:
                time.sleep(self.delay_reply[name])
            for i, msg in enumerate(replies):
                if i:
                    time.sleep(self.movej_time_s)
                self._send(conn, msg)
        return True

    def _replies(self, name: str, cmd: dict, fail: bool) -> list[dict]:
        ok = not fail
        if name == "get_arm_software_info":
            build = {"build_time": "2024/01/01 00:00:00", "version": "V1.4.6"}
            return [
                {
                    "Product_version": "RM65-B",
                    "algorithm_info": {"version": "1.2.3"},
                    "command": "arm_software_info",
                    "ctrl_info": build,
                    "dynamic_info": {"model_version": "1"},
                    "plan_info": build,
                }
            ]
        if name == "get_arm_current_trajectory":
            return [{"state": "arm_current_trajectory", "type": "none", "data": self.joints_mdeg}]
        if name == "get_realtime_push":
            custom = {"expand_state": False, "joint_speed": False, "lift_state": False}
            return [
                {
                    "command": "get_realtime_push",
                    "custom": custom,
                    "cycle": 1,
                    "enable": False,
                    "ip": "127.0.0.1",
                    "port": 8089,
                }
            ]
        if name == "get_current_work_frame":
            return [
                {"state": "current_work_frame", "frame_name": "World", "pose": self.work_frame_pose}
            ]
        if name == "get_current_tool_frame":
            return [
                {
                    "state": "current_tool_frame",
                    "tool_name": "Arm_Tip",
                    "payload": 0,
                    "pose": self.tool_frame_pose,
                    "position": [0, 0, 0],
                }
            ]
        if name == "get_install_pose":
            return [{"state": "install_pose", "pose": [0, 0, 0]}]
        limits = [round(v * 1e3) for v in np.rad2deg(rm65.JOINT_LIMIT)]
        if name == "get_joint_min_pos":
            return [{"state": "joint_min_pos", "min_pos": [-v for v in limits]}]
        if name == "get_joint_max_pos":
            return [{"state": "joint_max_pos", "max_pos": limits}]
        if name == "get_joint_max_acc":
            return [{"state": "joint_max_acc", "joint_acc": [100000] * 6}]
        if name == "get_joint_max_speed":  # RPM * 1000 on the wire (180 deg/s = 30 RPM)
            rpm = [round(v * 1e3) for v in np.rad2deg(rm65.JOINT_SPEED_MAX) / 6.0]
            return [{"state": "joint_max_speed", "joint_speed": rpm}]
        if name == "get_DH_data":
            return [
                {
                    "command": "get_DH_data",
                    **{f"joint_{i + 1}": row for i, row in enumerate(_DH_ROWS)},
                }
            ]
        if name == "set_arm_run_mode":
            if ok:
                self.run_mode = int(cmd.get("mode", -1))
            return [{"command": "set_arm_run_mode", "mode": ok}]
        if name == "get_current_arm_state":
            err = [0] if ok else [4097]
            return [
                {
                    "state": "current_arm_state",
                    "arm_state": {"joint": self.joints_mdeg, "pose": self.pose_wire, "err": err},
                }
            ]
        if name == "movej":
            if ok:
                self.joints_mdeg = [int(v) for v in cmd["joint"]]
                self.pose_wire = _flange_pose_wire(self.joints_mdeg)
            arrive = {
                "state": "current_trajectory_state",
                "trajectory_state": ok,
                "device": 0,
                "trajectory_connect": 0,
            }
            return [{"command": "movej", "receive_state": ok}] + ([arrive] if ok else [])
        if name == "movep_canfd":
            if ok and "pose" in cmd:
                self.pose_wire = [int(v) for v in cmd["pose"]]
            return []
        if name == "set_hand_angle":
            if ok:
                self.hand_angle = [int(v) for v in cmd["hand_angle"]]
            return [{"command": "set_hand_angle", "set_state": ok}]
        if name in ("set_arm_stop", "set_arm_slow_stop", "set_arm_pause"):
            return [{"command": name, name[len("set_") :]: ok}]
        return []  # unknown command: no answer, the SDK times out (-2)
