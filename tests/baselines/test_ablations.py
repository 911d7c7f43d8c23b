"""Ablation wiring through the one host loop: "w/o inversion" really starts from a random prior
latent (not the inverted one), "w/o IAAformer" really ranks by the given classifier fitness,
and the default runner is unchanged (inversion, alignment fitness)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cia_jax.adapt.host import AdaptConfig, Learned
from cia_jax.adapt.log import ExecutionLog
from cia_jax.baselines import ablations
from cia_jax.hardware.base import Execution, SafetyReport
from cia_jax.priors.format import Priors
from cia_jax.trajgan.model import TrajGANConfig
from cia_jax.trajgan.train import generate, init_state, to_params

STEPS = 16


def _priors(traj):
    traj = jnp.asarray(traj, jnp.float32)
    t = traj.shape[-2]
    lead = traj.shape[:-2]
    return Priors(
        wrist_pos=traj[..., :3],
        wrist_rot=traj[..., 3:6],
        keypoints_2d=traj[..., None, :2],
        contact=traj[..., 6],
        object_box=jnp.zeros((*lead, t, 4)),
        mask=jnp.ones((*lead, t), bool),
    )


class FakeRobot:
    """Executes nothing: the priors are the commanded trajectory; records what it was sent."""

    def __init__(self):
        self.sent = []

    def validate(self, traj, confidence=None, start_q=None):
        return SafetyReport(True, [], np.zeros((len(traj), 6)))

    def execute(self, traj, layout=None, *, confidence=None, start_q=None, execution_id=None):
        self.sent.append(np.asarray(traj))
        return Execution(priors=_priors(traj), success=False, info={})


@pytest.fixture(scope="module")
def learned():
    cfg = TrajGANConfig.quick(steps=STEPS, num_steps=200)
    data = jnp.asarray(np.random.default_rng(0).normal(size=(8, STEPS, 7)), jnp.float32)
    gan = to_params(cfg, init_state(cfg, data, jax.random.PRNGKey(0)))
    dirs = jnp.eye(8)[:3]
    return Learned(
        iaa_params=None,
        iaa_config=None,
        gan_params=gan,
        directions=dirs,
        z_human=jnp.zeros((1, 4, 2)),
        mask_human=jnp.ones((1, 4), bool),
    )


CFG = AdaptConfig(
    population=6, executions=3, elites=2, iterations=1, min_confidence=0.0, restarts=2
)


def _run(run, learned, tmp_path, fitness):
    robot = FakeRobot()
    calls = []

    def fit(p, key):
        calls.append(int(p.wrist_pos.shape[0]))
        return fitness(p)

    simulate = lambda layouts, trajs, starts=None: (_priors(trajs), jnp.zeros(trajs.shape[0], bool))
    runner = ablations.make_runner(
        run,
        "grasp",
        learned,
        CFG,
        simulate,
        robot,
        lambda lay: jnp.array([0.3, -0.2, 0.0]),
        ExecutionLog(tmp_path / f"{run}.jsonl"),
        lambda s: None,
        cls_fitness=fit if run == "no_iaaformer" else None,
    )
    if run != "no_iaaformer":
        runner.fitness_fn = fit  # score without an IAAformer (the init latent path is under test)
    row = runner.run_trial(0, None, jax.random.PRNGKey(5))
    return row, robot, calls, runner


def test_random_latent_replaces_inversion(learned, tmp_path):
    score = lambda p: np.asarray(p.wrist_pos[:, -1, 0])
    row_inv, robot_inv, _, _ = _run("cia", learned, tmp_path, score)
    row_rand, robot_rand, _, _ = _run("no_inversion", learned, tmp_path, score)
    k_inv, _ = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(5), 0))
    v = jax.random.normal(k_inv, (8,))
    expected = np.asarray(generate(learned.gan_params, v))
    np.testing.assert_allclose(
        robot_rand.sent[0], expected, atol=1e-4
    )  # the first execution is G(random v)
    assert np.abs(robot_inv.sent[0] - robot_rand.sent[0]).max() > 1e-3  # and not G(v_init)
    assert row_rand["confidence"] == 1.0 and row_inv["confidence"] < 1.0
    assert set(row_rand) >= {"no_iteration", "iteration_1"}


def test_classifier_fitness_ranks_the_candidates(learned, tmp_path):
    score = lambda p: -np.asarray(jnp.abs(p.wrist_pos[:, :, 1] + 0.2).mean(1))
    row, robot, calls, runner = _run("no_iaaformer", learned, tmp_path, score)
    assert (
        calls[0] == 1 and calls[1] == CFG.population
    )  # the init execution, then the simulated candidates
    recs = [runner.log.get(f"t000/i1/e{j:03d}") for j in range(CFG.executions)]
    got = np.array([r["reward"] for r in recs])
    ref = np.array([score(_priors(np.asarray(r["trajectory"])[None]))[0] for r in recs])
    np.testing.assert_allclose(got, ref, atol=1e-4)  # the logged reward is the classifier's
    assert ablations.row_value("no_iaaformer", row, 1) == row["iteration_1"]
    assert ablations.row_value("no_interactions", row, 1) == row["no_iteration"]
    with pytest.raises(ValueError, match="cls_fitness"):
        ablations.runner_options("no_iaaformer")


class FirstFailsRobot(FakeRobot):
    """Its first execution fails and every later one succeeds (the row's booleans then differ)."""

    def execute(self, traj, layout=None, *, confidence=None, start_q=None, execution_id=None):
        ex = super().execute(traj, layout, execution_id=execution_id)
        return Execution(priors=ex.priors, success=len(self.sent) > 1, info={})


def test_finished_trial_is_read_back_from_the_log_without_simulating(learned, tmp_path):
    score = lambda p: np.asarray(p.wrist_pos[:, -1, 0])
    sims = []

    def simulate(layouts, trajs, starts=None):
        sims.append(trajs.shape[0])
        return _priors(trajs), jnp.zeros(trajs.shape[0], bool)

    def runner(robot, log):
        r = ablations.make_runner(
            "no_inversion",
            "grasp",
            learned,
            CFG,
            simulate,
            robot,
            lambda lay: jnp.array([0.3, -0.2, 0.0]),
            log,
            lambda s: None,
        )
        r.fitness_fn = lambda p, key: score(p)
        return r

    path = tmp_path / "log.jsonl"
    robot = FirstFailsRobot()
    live = runner(robot, ExecutionLog(path)).run_trial(0, None, jax.random.PRNGKey(5))
    assert sims == [CFG.population] and len(robot.sent) == 1 + CFG.executions + 1
    assert {live["no_iteration"], live["iteration_1"]} == {
        False,
        True,
    }  # G(v_init) failed, the policy succeeded
    assert live["executed_1"] == CFG.executions

    sims.clear()
    again = FirstFailsRobot()
    assert runner(again, ExecutionLog(path)).run_trial(0, None, jax.random.PRNGKey(5)) == live
    assert sims == [] and again.sent == []  # read from the log: nothing simulated or executed

    # Without the last policy record the trial is not finished: the loop replays it (simulating
    # the population again), reads the recorded candidates back and executes only the policy.
    lines = path.read_text().splitlines()
    cut = tmp_path / "cut.jsonl"
    cut.write_text("\n".join(line for line in lines if '"t000/i1/policy"' not in line) + "\n")
    resumed = FirstFailsRobot()
    row = runner(resumed, ExecutionLog(cut)).run_trial(0, None, jax.random.PRNGKey(5))
    assert sims == [CFG.population] and len(resumed.sent) == 1
    assert row["no_iteration"] == live["no_iteration"] and row["executed_1"] == live["executed_1"]
