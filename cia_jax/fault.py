"""Deterministic fault injection for the crash tests: `CIA_FAULT=point:count` SIGKILLs the
process the `count`-th time it passes the named point (1-based), so a test can kill a run at
an exact place (mid-training, mid-TS-CEM, mid-append) and check that the resumed run is the run
it continues. Unset (always, outside the tests), every point is a dictionary lookup.

Named points (where each is passed):
  priors            after the demonstrations are loaded or generated (`experiments.run`)
  iaa_epoch         after each IAAformer epoch, before its checkpoint (`align.train`)
  gan_chunk         after each TrajGAN chunk, before its checkpoint (`trajgan.train`)
  inversion         after a trial's GAN inversion (`adapt.host`)
  tscem             after an iteration's candidates are simulated and ranked (`adapt.host`)
  execution         after the adapter executed, before the record is appended (`adapt.host`)
  append            inside an append: half of the record's bytes are written, then the kill
                    (a torn last line, as a power loss leaves it; `adapt.log`)
"""

from __future__ import annotations

import os
import signal

POINTS = ("priors", "iaa_epoch", "gan_chunk", "inversion", "tscem", "execution", "append")
_counts: dict[str, int] = {}


def _target() -> tuple[str, int] | None:
    spec = os.environ.get("CIA_FAULT")
    if not spec:
        return None
    name, _, count = spec.partition(":")
    if name not in POINTS or not count.isdigit() or int(count) < 1:
        raise ValueError(
            f"CIA_FAULT={spec!r}: expected POINT:COUNT, POINT one of {', '.join(POINTS)}"
        )
    return name, int(count)


def armed(name: str) -> bool:
    """Counts a pass of point `name`; True when this pass is the one `CIA_FAULT` names."""
    target = _target()
    if target is None or target[0] != name:
        return False
    _counts[name] = _counts.get(name, 0) + 1
    return _counts[name] == target[1]


def kill() -> None:
    """SIGKILL on the own process: no handler, no `finally`, no flush runs."""
    os.kill(os.getpid(), signal.SIGKILL)


def point(name: str) -> None:
    """Kills the process here when `CIA_FAULT` names this pass of `name`."""
    if armed(name):
        kill()
