"""The host loop of Algorithm 1's adaptation phase, for one trial (one novel scene) or several.
About 530 lines because a trial's phases (inversion, the no-iteration execution, the TS-CEM
iterations, their resume from the execution log) are one sequence over one log, and the
drivers that run it alone or in lock step with other trials stay beside it.

1. Inversion: the scene's object position (the RGBD calibration's VE; in simulation the
   layout) becomes the contact target of the tool point (`synthetic.contact_tcp`), and GAN
   inversion gives `v_init` and the success confidence (rejected below the threshold).
2. `no_iteration`: `G(v_init)` is executed on the adapter.
3. Each TS-CEM iteration: `ask` many candidates, roll them out (the `simulate` callable:
   batched MJX, or on a CPU its MuJoCo C twin, `cia_jax.sim.rollout.make_batched_simulator`)
   on the scene as the host believes it to be and score them by the IAAformer reward (one
   call of `cia_jax.adapt.evaluate.evaluate`, the evaluation the sharded TS-CEM and the
   benchmark run too), rank them, send the best
   `executions` of them to the adapter (after the shared safety checks), score the recorded
   executions with the same reward, `tell` (refit on the elites of the *executed* ones, as
   the paper does with real executions; padded to `executions` with `-inf` and the elite
   count passed as data, so one compiled `tell` serves every iteration), and execute the
   policy of the iteration, the best-rewarded execution so far `G(v_init + beta* n_k*)` (the
   very trajectory that was executed): its success is the `iteration_i` row. (Success flags are only recorded; nothing in the loop reads them.)

Two choices the paper leaves open (both departures are recorded in the README):

- Feasible plans (`plan_dt` given, as `experiments.run` does): every generated trajectory is
  replaced by the joint-speed-limited path the controller commands for it
  (`cia_jax.adapt.feasible`), and that plan is what MJX ranks, the safety checks see and the
  adapter executes; the log keeps `G(v)` beside it as `generated`.
- One reward per trial: the human demonstrations the reward averages over are drawn once per
  trial, so the rewards of `G(v_init)`, of the candidates of every iteration and of the policies
  are comparable; the policy of an iteration is the best-rewarded execution so far, `G(v_init)`
  included.

A trial is a generator (`TrialRunner.trial_steps`) that yields what it needs next: a
population to roll out and score, or executions. `run_trial` answers it alone;
`run_together` advances many trials in lock step and answers the requests of all of them at
once (one simulator call for the populations, one adapter batch for the executions), with
results equal bit for bit to the trials run alone (`tests/e2e/test_together.py`). The
executions an iteration asks for go to the adapter as one batch (`hardware.base.execute_batch`:
the simulated robot runs them in one threaded MuJoCo C call; a real arm one after another).

Every execution goes to the `ExecutionLog` as its result comes (on a real arm, before the next
one starts); a resumed trial reads recorded executions back instead of executing them again.
The candidate draws depend only on the seeds and on recorded rewards, and the adapter's own
draws (the simulated robot's actuation delay) on the execution's id, which `execute` passes
along, so a resumed trial replays the same plan and the same executions. A controller fault mid-execution (the adapter stopped the arm) is
recorded as a failed execution with its reason (`rejected`, `fault: true`); a controller that
cannot be reached raises `ControllerUnavailable` out of the trial, recording nothing. A trial
whose last policy is recorded is finished: its row is read from the log without simulating
anything (`recorded_trial`), so a table over finished runs is assembled in minutes.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax import fault
from cia_jax.adapt.candidates import candidate_plans
from cia_jax.adapt.config import AdaptConfig
from cia_jax.adapt.evaluate import evaluate, evaluate_many, unwrap_rotations
from cia_jax.adapt.log import ExecutionLog
from cia_jax.adapt.reward import AlignmentReward
from cia_jax.adapt.tscem import TSCEM
from cia_jax.align.model import IAAConfig
from cia_jax.hardware.base import ControllerFault, ExecutionRequest, SafetyError, execute_batch
from cia_jax.priors.format import Priors, pad_batch
from cia_jax.tasks import robot_command
from cia_jax.trajgan import inversion


@dataclasses.dataclass
class Learned:
    """What the learning phase produced (host-side bundle)."""

    iaa_params: dict
    iaa_config: IAAConfig
    gan_params: object
    directions: jax.Array  # [K, 8]
    z_human: jax.Array  # [H, T, D]
    mask_human: jax.Array  # [H, T]
    # (robot_hz, human_hz): the reward puts robot executions on the human videos' clock
    # before embedding them (`AlignmentReward.resample`); None: embedded as they are
    reward_resample: tuple[float, float] | None = None


def _priors_to_record(p: Priors) -> dict:
    keys = ("wrist_pos", "wrist_rot", "keypoints_2d", "contact", "object_box")
    m = np.asarray(p.mask)
    return {k: np.asarray(getattr(p, k))[m].round(5) for k in keys}


@dataclasses.dataclass(frozen=True)
class _Item:
    """One execution a trial asks for: its log id and kind, the plan, where, the reward's key,
    the record's extra fields and the plan's carried start joints (or None)."""

    rec_id: str
    kind: str
    traj: np.ndarray
    layout: object
    key: jax.Array
    extra: dict
    start_q: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class _Evaluate:
    """A trial's population to roll out and score in its scene (`TrialRunner.evaluate`)."""

    latents: jax.Array
    layout: object
    key: jax.Array


# An adapter's timing and batching figures: left out of the record so that the records of one
# execution are equal however it was batched.
_VARYING_INFO = ("seconds", "batch")


class TrialRunner:
    """Runs trials of one task against one adapter, logging every execution.

    Args:
      task: task name.
      learned: the learning phase's outputs.
      cfg: `AdaptConfig` (`cia_jax.adapt.config`; a run's `RunConfig.adapt`).
      simulate: `fn(layouts [B], trajs [B, steps, 7], starts [B, 6] | None) -> (Priors [B, T],
        success [B])` (`starts`: the plans' carried start joints), the
        batched MJX rollout on the host's belief of the scene.
      adapter: an `Adapter` (`execute(traj, layout=..., execution_id=...) -> Execution`); its
        `ControllerUnavailable` (nothing executed, nothing recorded) ends the trial.
      contact_target: `fn(layout) -> [3]` tool position at contact (the inversion's target).
      log: the `ExecutionLog`.
      progress: `fn(str)` for progress lines.
      fitness_fn: optional `fn(robot Priors [B, T], key) -> [B]` fitness (higher is better) that
        replaces the IAAformer alignment fitness everywhere (ablation "w/o IAAformer"); it
        receives the priors with rotations already unwrapped. None: the alignment fitness.
      init_latent_fn: optional `fn(layout, key) -> [8]` initial latent that replaces GAN
        inversion (ablation "w/o inversion"); the confidence gate is then skipped (the row's
        `confidence` is 1.0) and `inversion_error_m` is `L_inv` of that latent. None: inversion.
      plan_dt: control period (seconds per trajectory row). When given, every generated
        trajectory is replaced by its feasible plan (`cia_jax.adapt.feasible`) before it is
        simulated, checked and executed; None sends `G(v)` as it is (the paper's loop).
    """

    def __init__(
        self,
        task,
        learned: Learned,
        cfg: AdaptConfig,
        simulate: Callable,
        adapter,
        contact_target: Callable,
        log: ExecutionLog,
        progress: Callable[[str], None] = print,
        fitness_fn: Callable | None = None,
        init_latent_fn: Callable | None = None,
        plan_dt: float | None = None,
    ):
        self.task, self.learned, self.cfg = task, learned, cfg
        self.simulate, self.adapter, self.contact_target = simulate, adapter, contact_target
        self.log, self.progress = log, progress
        self.fitness_fn, self.init_latent_fn = fitness_fn, init_latent_fn
        self.plan_dt = plan_dt
        self.strategy = TSCEM(
            num_directions=int(learned.directions.shape[0]),
            population=cfg.population,
            elites=cfg.elites,
            init_sigma_beta=cfg.init_sigma_beta,
        )
        self.exec_strategy = dataclasses.replace(self.strategy, population=cfg.executions)
        self.reward = AlignmentReward(
            learned.iaa_params,
            learned.z_human,
            learned.mask_human,
            learned.iaa_config,
            cfg.reward_demos,
            cfg.reward,
            learned.reward_resample,
        )

    # -- pieces -------------------------------------------------------------------------
    def plans(self, latents: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array | None]:
        """`(generated [B, steps, 7], to_execute [B, steps, 7], starts [B, 6] | None)` for
        latents `[B, 8]`: with `plan_dt`, the feasible plans and the joints each starts from
        (chosen once here, carried to the rollouts and the adapter); else `G(v)` itself, and
        the start branch is left to whoever executes it."""
        return candidate_plans(self.learned.gan_params, latents, self.plan_dt)

    def score(self, robot: Priors, key: jax.Array) -> jax.Array:
        """Fitness `[B]` of rotation-unwrapped robot priors: `fitness_fn` where given, else
        the alignment reward (`AlignmentReward`)."""
        if self.fitness_fn is not None:
            return np.asarray(self.fitness_fn(robot, key), np.float32)
        return self.reward(robot, key)

    def fitness(self, robot: Priors, key: jax.Array) -> np.ndarray:
        """Fitness `[B]` of a padded batch of robot priors (rotations unwrapped in time, as
        the human priors are), as numpy."""
        return np.asarray(self.score(unwrap_rotations(robot), key))

    def evaluate(self, latents: jax.Array, layout, key: jax.Array):
        """The candidates `[B, 8]` planned, rolled out by `simulate` in `layout` and scored
        (`cia_jax.adapt.evaluate.Scored`)."""
        gan = self.learned.gan_params
        return evaluate(
            self.task, self.plan_dt, self.simulate, self.score, gan, layout, latents, key
        )

    def execute(
        self, rec_id: str, kind: str, traj: np.ndarray, layout, key, extra: dict, start_q=None
    ) -> dict:
        """Executes (or reads back) one trajectory, the arm starting at `start_q [6]` (the
        plan's carried start; None: the adapter's own start branch); returns its log record."""
        return self.execute_many([_Item(rec_id, kind, traj, layout, key, extra, start_q)])[0]

    def execute_many(self, items: list[_Item]) -> list[dict]:
        """The log records of `items`, in order: recorded ones read back, the others executed
        on the adapter together (`hardware.base.execute_batch`: one threaded MuJoCo C batch on
        the simulated robot, one after another on a real arm) and each appended to the log as
        its result comes, before the next result is read."""
        records: list = [self.log.get(it.rec_id) for it in items]
        todo = [n for n, rec in enumerate(records) if rec is None]
        if not todo:
            return records
        reqs = [
            ExecutionRequest(
                robot_command(self.task, np.asarray(items[n].traj)),
                layout=items[n].layout,
                start_q=None
                if items[n].start_q is None
                else np.asarray(items[n].start_q, np.float32),
                execution_id=items[n].rec_id,
            )
            for n in todo
        ]
        t_prev = time.time()
        results = execute_batch(self.adapter, reqs)  # a list, or a generator (one at a time)
        share = (time.time() - t_prev) / len(reqs) if isinstance(results, list) else None
        for n, result in zip(todo, results, strict=True):
            now = time.time()
            seconds, t_prev = (share if share is not None else now - t_prev), now
            records[n] = self._record(items[n], result, seconds)
        return records

    def _record(self, it: _Item, result, seconds: float) -> dict:
        """Logs one execution's result (an `Execution` or the `SafetyError` it raised)."""
        record = {"id": it.rec_id, "kind": it.kind, "trajectory": np.asarray(it.traj).round(5)}
        record.update(it.extra)
        if "generated" in record:
            record["generated"] = np.asarray(record["generated"]).round(5)
        if it.start_q is not None:
            record["start_q"] = np.asarray(it.start_q, np.float32).round(6)
        if isinstance(result, SafetyError):  # refused before motion, or a controller fault
            record.update(rejected=str(result), reward=None, success=False, priors=None)
            record["seconds"] = seconds
            if isinstance(result, ControllerFault):
                record["fault"] = True
                self.progress(
                    f"  execution {it.rec_id}: controller fault, recorded as failed: {result}"
                )
            fault.point("execution")
            return self.log.append(record)
        robot = pad_batch([result.priors])
        reward = float(self.fitness(robot, it.key)[0])
        record.update(
            rejected=None,
            reward=reward,
            success=bool(result.success) if result.success is not None else None,
            priors=_priors_to_record(result.priors),
            seconds=seconds,
            info={
                k: v
                for k, v in result.info.items()
                if isinstance(v, int | float | str | bool) and k not in _VARYING_INFO
            },
        )
        fault.point("execution")
        return self.log.append(record)

    # -- one trial -------------------------------------------------------------------------
    def run_trial(self, trial: int, layout, key: jax.Array) -> dict:
        """Adapts to one scene; returns `{"confidence", "no_iteration", "iteration_1", ...}`."""
        return self.run_together([(trial, layout)], key)[0]

    def run_together(self, trials: list[tuple[int, object]], key: jax.Array) -> list[dict]:
        """Adapts to several scenes `[(trial, layout)]` at once; returns their rows in order.

        Each trial is the same sequence (`trial_steps`); they advance in lock step, and at
        every step the populations of all trials waiting on a rollout are scored in one
        simulator call (`evaluate_many`) and the executions of all trials waiting on the robot
        go to the adapter in one batch (`execute_many`). Every population and every
        execution gets exactly what it gets when its trial runs alone, so the rows and the
        execution records are those of the trials run one after another (only the log's
        order and the timings differ); a resumed run reads the recorded executions back as
        the sequential loop does. One trial is the sequential loop.
        """
        steps = [self.trial_steps(t, lay, key) for t, lay in trials]
        rows: list = [None] * len(steps)
        pending = {}
        for n, g in enumerate(steps):
            self._advance(n, g, None, pending, rows)
        while pending:
            evals = [n for n, r in pending.items() if isinstance(r, _Evaluate)]
            execs = [n for n, r in pending.items() if isinstance(r, list)]
            answers = {}
            if evals:
                scored = self.evaluate_many([pending[n] for n in evals])
                answers.update(zip(evals, scored, strict=True))
            if execs:
                flat = [it for n in execs for it in pending[n]]
                recs = iter(self.execute_many(flat))
                answers.update({n: [next(recs) for _ in pending[n]] for n in execs})
            for n in sorted(answers):
                del pending[n]
                self._advance(n, steps[n], answers[n], pending, rows)
        return rows

    @staticmethod
    def _advance(n: int, gen, answer, pending: dict, rows: list) -> None:
        """Sends `answer` to trial `n`'s sequence; records its next request or its row."""
        try:
            pending[n] = gen.send(answer)
        except StopIteration as done:
            rows[n] = done.value

    def evaluate_many(self, reqs: list[_Evaluate]) -> list:
        """`evaluate` of each request; several in one simulator call (`evaluate_many`)."""
        if len(reqs) == 1:
            r = reqs[0]
            return [self.evaluate(r.latents, r.layout, r.key)]
        gan = self.learned.gan_params
        return evaluate_many(
            self.task,
            self.plan_dt,
            self.simulate,
            self.score,
            gan,
            [r.layout for r in reqs],
            [r.latents for r in reqs],
            [r.key for r in reqs],
        )

    def trial_steps(self, trial: int, layout, key: jax.Array):
        """One trial as a generator: it yields an `_Evaluate` (answered with the population's
        `Scored`) or a list of `_Item`s to execute (answered with their log records), and
        returns the trial's row (`run_trial`, `run_together` drive it)."""
        cfg, lr = self.cfg, self.learned
        k_inv, k_cem = jax.random.split(jax.random.fold_in(key, trial))
        target = jnp.asarray(self.contact_target(layout))[None]
        if self.init_latent_fn is None:
            inv = inversion.invert(lr.gan_params, target, k_inv, restarts=cfg.restarts)
            v_init, conf, err = inv.v[0], float(inv.confidence[0]), float(inv.loss[0])
        else:  # an ablation's initial latent: no inversion, no confidence gate
            v_init = jnp.asarray(self.init_latent_fn(layout, k_inv), jnp.float32)
            conf, err = 1.0, float(inversion.inversion_loss(lr.gan_params, v_init, target[0]))
        out = {"trial": trial, "confidence": conf, "inversion_error_m": err}
        fault.point("inversion")
        if conf < cfg.min_confidence:
            self.progress(
                f"  trial {trial}: rejected by inversion (confidence {conf:.3f} < {cfg.min_confidence})"
            )
            out.update(rejected=True, **{name: False for name in self.row_names()})
            return out
        done = self.recorded_trial(trial)
        if done is not None:
            self.progress(
                f"  trial {trial}: every execution is in the log; read back, nothing simulated or executed"
            )
            return {**out, **done}
        gen0, plan0, start0 = (
            None if x is None else np.asarray(x[0]) for x in self.plans(v_init[None])
        )
        # One reward per trial: the same randomly chosen human demonstrations score every
        # execution and every simulated candidate of this trial, so rewards of different
        # iterations (and of G(v_init)) are comparable and "best so far" means something.
        k_rew = jax.random.fold_in(k_cem, 0)
        (rec,) = yield [
            _Item(
                f"t{trial:03d}/init",
                "policy",
                plan0,
                layout,
                k_rew,
                {"trial": trial, "iteration": 0, **self._generated(gen0)},
                start0,
            )
        ]
        out["no_iteration"] = bool(rec["success"])
        state = self.strategy.init(lr.directions, v_init)
        if rec["reward"] is not None:  # G(v_init) (beta = 0) is the best so far until beaten
            state = state.replace(best_fitness=jnp.asarray(rec["reward"], jnp.float32))
        # The best-rewarded execution so far, kept as the exact trajectory that was executed:
        # regenerating it from (k, beta) gives a plan that differs in the last bits, and near a
        # wrist singularity that is enough to send the safety checks' IK onto another branch
        # (seen: a plan that had just run was refused as the policy).
        reward0 = -np.inf if rec["reward"] is None else float(rec["reward"])
        best_ex = {
            "reward": reward0,
            "traj": plan0,
            "gen": gen0,
            "start": start0,
            "k": 0,
            "beta": 0.0,
        }
        for it in range(1, cfg.iterations + 1):
            k_it = jax.random.fold_in(k_cem, it)
            k_ask = jax.random.fold_in(k_it, 1)
            latents, kk, beta, state = self.strategy.ask(state, k_ask)
            scored = yield _Evaluate(latents, layout, k_rew)
            gens, trajs, starts = scored.generated, scored.plans, scored.starts
            sim_fit, sim_success = np.asarray(scored.fitness), np.asarray(scored.success)
            ranked = np.argsort(-np.nan_to_num(sim_fit, nan=-np.inf))
            fault.point("tscem")
            order = self.select_safe(trial, it, ranked, trajs, starts)
            if not order:  # nothing safe to try: keep the distribution, policy = best so far
                self.progress(f"  trial {trial} iter {it}: no candidate passed the safety checks")
            recs = yield [
                _Item(
                    f"t{trial:03d}/i{it}/e{j:03d}",
                    "candidate",
                    np.asarray(trajs[c]),
                    layout,
                    k_rew,
                    {
                        "trial": trial,
                        "iteration": it,
                        "k": int(kk[c]),
                        "beta": float(beta[c]),
                        "sim_reward": float(sim_fit[c]),
                        "sim_success": bool(sim_success[c]),
                        **self._generated(gens[c]),
                    },
                    _row(starts, c),
                )
                for j, c in enumerate(order)
            ]
            fits = []
            for c, r in zip(order, recs, strict=True):
                fits.append(-np.inf if r["reward"] is None else r["reward"])
                if fits[-1] > best_ex["reward"]:
                    best_ex = {
                        "reward": fits[-1],
                        "traj": np.asarray(trajs[c]),
                        "gen": np.asarray(gens[c]),
                        "start": _row(starts, c),
                        "k": int(kk[c]),
                        "beta": float(beta[c]),
                    }
            if order:  # padded to `executions` (-inf ranks last): one compiled `tell`
                pad = cfg.executions - len(order)
                kk_e = jnp.asarray([int(kk[c]) for c in order] + [0] * pad, jnp.int32)
                beta_e = jnp.asarray([float(beta[c]) for c in order] + [0.0] * pad, jnp.float32)
                fit_e = jnp.asarray(fits + [-np.inf] * pad, jnp.float32)
                n_elites = min(cfg.elites, len(order))
                state = self.exec_strategy.tell(state, kk_e, beta_e, fit_e, elites=n_elites)
            # The policy after this iteration: the best-rewarded execution so far (the reward is
            # the only success signal the method has; the refit mean can fall between elites
            # of different directions).
            k_pol, b_pol, genp, trajp = (
                best_ex["k"],
                best_ex["beta"],
                best_ex["gen"],
                best_ex["traj"],
            )
            (rec,) = yield [
                _Item(
                    f"t{trial:03d}/i{it}/policy",
                    "policy",
                    trajp,
                    layout,
                    k_rew,
                    {
                        "trial": trial,
                        "iteration": it,
                        "k": k_pol,
                        "beta": b_pol,
                        **self._generated(genp),
                    },
                    best_ex["start"],
                )
            ]
            out[f"iteration_{it}"] = bool(rec["success"])
            out[f"executed_{it}"] = len(order)
            best = max(fits) if fits else float("nan")
            self.progress(
                f"  trial {trial} iter {it}: executed {len(order)} elites (best reward {best:.3f}), "
                f"policy k={k_pol} beta={b_pol:+.2f} success={rec['success']}"
            )
        return out

    def recorded_trial(self, trial: int) -> dict | None:
        """The row of a trial whose last policy is already in the log (a finished trial of a
        resumed run), read from the records alone; None if the trial is not finished. A finished
        trial replayed through the loop would give the same row (every execution is read back),
        but only after simulating every iteration's population again."""
        its = self.cfg.iterations
        if self.log.get(f"t{trial:03d}/i{its}/policy") is None:
            return None
        row = {"no_iteration": bool(self.log.get(f"t{trial:03d}/init")["success"])}
        for it in range(1, its + 1):
            row[f"iteration_{it}"] = bool(self.log.get(f"t{trial:03d}/i{it}/policy")["success"])
            n = 0
            while self.log.get(f"t{trial:03d}/i{it}/e{n:03d}") is not None:
                n += 1
            row[f"executed_{it}"] = n
        return row

    def select_safe(self, trial: int, it: int, ranked: np.ndarray, trajs, starts=None) -> list[int]:
        """The best-ranked candidates that pass the adapter's safety checks (from their carried
        start joints `starts [B, 6]`), at most `executions` of them (candidates that would be
        rejected are never sent)."""
        rec = self.log.get(f"t{trial:03d}/i{it}/e000")
        chosen, skipped = [], 0
        for c in ranked:
            if len(chosen) == self.cfg.executions:
                break
            q0 = _row(starts, c)
            if self.adapter.validate(robot_command(self.task, np.asarray(trajs[c])), start_q=q0).ok:
                chosen.append(int(c))
            else:
                skipped += 1
        if skipped and rec is None:
            self.progress(
                f"  trial {trial} iter {it}: {skipped} better-ranked candidates failed the safety checks"
            )
        return chosen

    def _generated(self, gen) -> dict:
        """`{"generated": G(v)}` for the log record when a feasible plan is executed instead."""
        return {} if self.plan_dt is None else {"generated": np.asarray(gen)}

    def row_names(self) -> list[str]:
        return ["no_iteration"] + [f"iteration_{i}" for i in range(1, self.cfg.iterations + 1)]


def _row(batch, i: int):
    """Row `i` of an optional batch (`starts [B, 6]` or None) as numpy, or None."""
    return None if batch is None else np.asarray(batch[i])
