"""The one protocol every robot adapter implements (simulated robot, Realman RM65, ...).

A trajectory is `[steps, 7]` in the anchor frame (robot origin: x forward, y left, z up):
tcp position in metres, tcp rotation as axis-angle (radians), gripper command in [0, 1]
(0 open, 1 closed). An adapter first validates it with the shared safety checks
(`cia_jax.hardware.safety`); a refused trajectory never reaches the actuators. Execution
returns what the robot actually did as robot-side priors (the tool centre point is the
wrist, `K = 1` keypoint), which the alignment reward scores against the human videos.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol, runtime_checkable

import jax
import numpy as np

from cia_jax.priors.format import Priors


class SafetyError(RuntimeError):
    """A trajectory was refused by the safety checks, or the robot faulted (one-line message)."""


class ControllerFault(SafetyError):
    """The controller faulted while a trajectory was executing (no reply, an error code, a
    dropped link, a joint error state); the adapter sent its stop before raising. The execution
    is over and is never resumed: a later execution starts again from its approach move."""


class ControllerUnavailable(ConnectionError):
    """The controller cannot be reached (connect failed, or no reply after reconnecting), or
    it is not ready to move (an error state before any motion). Nothing was executed and
    nothing is recorded: the run ends, and the same command resumes once the arm is back.

    Attributes:
      address: `"ip:port"`.
      code: the SDK's return code of the call that failed (None where the SDK gave none).
    """

    def __init__(self, message: str, address: str, code: int | None = None):
        super().__init__(message)
        self.address, self.code = address, code


@dataclasses.dataclass(frozen=True)
class SafetyReport:
    """Outcome of the pre-motion safety checks.

    Attributes:
      ok: True when every check passed.
      reasons: one line per failed check (empty when `ok`).
      joints: `[steps, 6]` joint trajectory (radians) from the IK, i.e. what a joint-space
        adapter would stream; meaningful only where the IK converged.
      info: numbers behind the checks (max joint step, max speed, IK residuals, ...).
    """

    ok: bool
    reasons: list[str]
    joints: np.ndarray
    info: dict[str, Any] = dataclasses.field(default_factory=dict)

    def raise_if_failed(self) -> None:
        """Raises `SafetyError` naming every failed check."""
        if not self.ok:
            raise SafetyError("trajectory refused: " + "; ".join(self.reasons))


@dataclasses.dataclass
class Execution:
    """What one executed trajectory produced.

    Attributes:
      priors: robot-side `Priors` recorded while executing (tcp as the wrist, anchor frame).
      success: task success if the adapter can tell (simulator), else None (real arm).
      info: timing and diagnostics (`t_start`, `t_end`, `duration_s`, `frames`, ...).
    """

    priors: Priors
    success: bool | None
    info: dict[str, Any] = dataclasses.field(default_factory=dict)


@runtime_checkable
class Adapter(Protocol):
    """A robot that executes anchor-frame trajectories and records robot-side priors.

    Use as a context manager: `with RealmanRM65(...) as robot: robot.execute(traj)`;
    `__exit__` calls `stop()` on an exception and always `close()`.
    """

    def connect(self) -> None:
        """Opens the link to the robot (idempotent)."""
        ...

    def validate(
        self,
        traj: jax.Array | np.ndarray,
        confidence: float | None = None,
        start_q: np.ndarray | None = None,
    ) -> SafetyReport:
        """Runs the shared safety checks on `traj [steps, 7]`; moves nothing.

        Args:
          traj: `[steps, 7]` anchor-frame trajectory (metres, axis-angle, gripper in [0, 1]).
          confidence: the plan's success confidence (Eq. confidence); None skips that check.
          start_q: `[6]` joints (radians) the plan was built from
            (`cia_jax.adapt.feasible.feasible_plan_and_start`); must solve `traj[0]`. None:
            the adapter finds the start branch itself (`cia_jax.hardware.safety.start_branch`).
        """
        ...

    def execute(
        self,
        traj: jax.Array | np.ndarray,
        layout: Any = None,
        *,
        confidence: float | None = None,
        start_q: np.ndarray | None = None,
        execution_id: str | None = None,
    ) -> Execution:
        """Validates, then executes `traj [steps, 7]`; raises `SafetyError` if refused,
        `ControllerFault` (a `SafetyError`) if the robot faulted and was stopped, and
        `ControllerUnavailable` if the robot cannot be reached or is not ready to move.

        Args:
          traj: `[steps, 7]` anchor-frame trajectory (metres, axis-angle, gripper in [0, 1]).
          layout: the task layout (object position etc.) where the adapter needs it.
          confidence, start_q: as in `validate`.
          execution_id: the log record's id (`tNNN/init`, `tNNN/iK/eJJJ`, `tNNN/iK/policy`);
            every random draw of an execution derives from it (and the seeds), never from a
            counter in the adapter, so a resumed run replays the same draws.
        """
        ...

    def stop(self) -> None:
        """Stops all motion as fast as the robot allows."""
        ...

    def close(self) -> None:
        """Releases the link (idempotent)."""
        ...

    def __enter__(self) -> Adapter: ...

    def __exit__(self, exc_type, exc, tb) -> None: ...


@dataclasses.dataclass(frozen=True)
class ExecutionRequest:
    """One trajectory to execute (the arguments of `Adapter.execute`, as data)."""

    traj: Any
    layout: Any = None
    confidence: float | None = None
    start_q: Any = None
    execution_id: str | None = None


def execute_each(adapter, requests):
    """Executes `requests` (`ExecutionRequest`s) one after another on `adapter`, yielding each
    one's `Execution`, or the `SafetyError` (`ControllerFault` included) it was refused or
    stopped with, before the next one starts: a caller that records each result as it comes
    loses nothing when a later execution fails. `ControllerUnavailable` ends the iteration
    (raised). What `AdapterBase.execute_batch` does unless an adapter can do better."""
    for r in requests:
        try:
            yield adapter.execute(
                r.traj,
                layout=r.layout,
                confidence=r.confidence,
                start_q=r.start_q,
                execution_id=r.execution_id,
            )
        except SafetyError as e:
            yield e


def execute_batch(adapter, requests):
    """`adapter.execute_batch(requests)` where the adapter has one (the simulated robot runs
    a batch in one threaded MuJoCo C call), else `execute_each` (a real arm, a test double)."""
    batch = getattr(adapter, "execute_batch", None)
    return batch(requests) if batch is not None else execute_each(adapter, requests)


class AdapterBase:
    """Context-manager plumbing shared by concrete adapters (`connect` on enter), and
    `execute_batch`: the requests one after another (`execute_each`)."""

    def execute_batch(self, requests):
        """Yields, per `ExecutionRequest`, its `Execution` or the `SafetyError` it raised, in
        order (see `execute_each`)."""
        return execute_each(self, requests)

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is not None:
                self.stop()
        finally:
            self.close()
