"""`experiments.close_fridge_approach`: the approaches it compares (the rollouts themselves are
`sim.rollout.rollout_c_batch`, checked against MJX and MuJoCo C in `tests/sim/`)."""

import jax
import numpy as np
import pytest

from cia_jax.tasks import HOME_RANGES, get
from experiments import close_fridge_approach as cfa


def test_approaches_start_at_rest_and_reach_the_reference_through_the_waypoint():
    t = get("close_fridge")
    lay = t.sample_layout(jax.random.PRNGKey(3))
    home = np.array([np.mean(HOME_RANGES[k]) for k in "xyz"], np.float32)
    via = np.asarray(t.demo_object(lay)["via"])
    ref = np.asarray(t.reference(lay, 48))
    n = cfa.APPROACH_ROWS
    for waypoint in (None, via):
        tr = cfa.approach_then_reference(lay, home, waypoint)
        assert tr.shape == (n + 48, 7) and np.all(tr[:n, 6] == 0.0)
        np.testing.assert_allclose(tr[0, :3], home, atol=1e-6)
        np.testing.assert_array_equal(tr[n:], ref)
    straight = cfa.approach_then_reference(lay, home, None)[:n, :3]
    legs = cfa.approach_then_reference(lay, home, via)[:n, :3]
    # the straight one is on the line to the pre-grasp pose; the other passes near the waypoint
    # and stays in the box of its three points
    d = ref[0, :3] - home
    off = (straight - home) - np.outer((straight - home) @ d / (d @ d), d)
    assert np.abs(off).max() < 1e-5
    assert np.linalg.norm(legs - via, axis=1).min() < 0.05
    pts = np.stack([home, via, ref[0, :3]])
    assert np.all(legs >= pts.min(0) - 1e-6) and np.all(legs <= pts.max(0) + 1e-6)


def test_bad_layout_count_is_refused(capsys):
    with pytest.raises(SystemExit) as e:
        cfa.main(["--layouts", "0"])
    assert e.value.code == 2 and "--layouts 0: must be at least 1" in capsys.readouterr().err
