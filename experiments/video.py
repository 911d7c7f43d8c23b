"""Execution videos: every policy execution of a run, replayed in MuJoCo C and rendered beside
the human demonstration the reward aligns it with (about 400 lines because the replay, the
side-by-side render and the index with its replay checks are one pass over the log).

`experiments.run` calls `write_videos` after adaptation for the first `--videos N` trials
(default 3, `all`, or none with `--no-video`; about 2 s a video on a laptop CPU); it writes
`WORKDIR/videos/trialNNN_iterI.mp4` for each such trial's `G(v_init)` execution (`iter0`, the
"no iteration" row) and the policy of every TS-CEM iteration, and `WORKDIR/videos/index.json`.

- Replay. The execution log keeps the executed trajectory and the actuation delay, not the
  simulator states, so each one is run again on the same scene: `SimRobot.true_scene` of the
  trial's layout (the perturbed object pose and physics, fixed per scene) and `rollout_c` with
  the logged delay. `index.json` records how far the replayed tool point is from the logged
  one (`replay_max_tcp_err_m`, 0 up to the log's 5-decimal rounding) and whether the success
  flag agrees, so a replay of another scene cannot pass silently.
- Frames. `mujoco.Renderer` from `scene_cam` (the camera the robot's priors are projected
  through), one frame per `every`-th control period, shadows, reflections and skybox off (on
  a CPU the renderer is Mesa's llvmpipe, and they cost 5x). Drawn on it: the tool point and
  object box of the logged priors (what the reward saw, through the perturbed camera).
- Human panel. The reward's demonstrations are the ones `alignment_fitness` draws with the
  trial's reward key (`reward_key`, the host loop's derivation); the panel shows the one
  closest to this execution, at frame `nn(t)`, the nearest neighbour in IAAformer embedding
  space of robot frame `t` (`cia_jax.align.selection.alignment_distance`): the synthetic body
  as a stick figure of its 2D keypoints and the object box, in the demonstration's own camera.
  The reward recomputed from the log (`reward_replayed`) must equal the logged one.
- Encoding: H.264 (yuv420p, plays in browsers) through `imageio` + `imageio-ffmpeg`, and the
  middle frame as a PNG poster for the report, each written to a temporary name and renamed,
  so a killed run leaves no half-written file; a rerun of the same workdir renders only what
  is missing.
"""

from __future__ import annotations

import functools
import json
import os
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

FRAME_W, FRAME_H = 320, 240  # robot view and human panel, each (4:3, as scene_cam)
HEADER_H = 32  # text strip above both; 640 x 272 is a multiple of 16 (H.264 macroblocks)
# Render every k-th control period (one period = substeps physics steps): 2 gives 32 frames at
# 6.25 fps for the 5.12 s of a default trajectory. Every period doubles the render cost, which
# on two shared CPU cores (llvmpipe) made the videos 8.7 % of a quick run's time.
EVERY = 2
POLICY_IDS = ("init",)  # plus "i{it}/policy" for every iteration


def reward_key(seed: int, trial: int) -> jax.Array:
    """The key the host loop scores every execution of `trial` with (`TrialRunner.run_trial`
    called with the stream "adapt" of `cia_jax.seeds` by `experiments.trials.run_trials`): it
    picks the reward's human demonstrations. Checked against the logged rewards in `tests/`."""
    from cia_jax import seeds

    _, k_cem = jax.random.split(jax.random.fold_in(seeds.stream_key(seed, "adapt"), trial))
    return jax.random.fold_in(k_cem, 0)


def trial_layout(task: str, seed: int, trial: int):
    """The novel layout of `trial` (as `experiments.trials.novel_layout` draws it)."""
    from cia_jax import seeds
    from cia_jax.sim import scenes

    return scenes.sample_layout(task, seeds.stream_key(seed, "novel_layouts", trial))


@functools.partial(jax.jit, static_argnames=("config", "n_demos", "distance", "resample"))
def nearest_frames(
    params,
    robot,
    z_human,
    mask_human,
    key,
    config,
    n_demos: int,
    distance: str = "two_sided",
    resample: tuple[float, float] | None = None,
):
    """The reward's demonstrations and the nearest-neighbour alignment to each (pure, jitted).

    Args:
      params: IAAformer parameters; config: its `IAAConfig` (static).
      robot: padded batch `[1, T, ...]` of the execution's priors, rotations unwrapped.
      z_human: `[H, T_h, D]` human embeddings; mask_human: `[H, T_h]`.
      key: the trial's reward key; n_demos: demonstrations the reward averages over (static).
      distance: the reward's distance (static; `AdaptConfig.reward`).
      resample: the reward's `(robot_hz, human_hz)` or None (static; `Learned.reward_resample`):
        the execution is embedded on the human clock and each robot frame shows the nearest
        frame of the resampled one at its time.

    Returns:
      `(idx [n_demos], nn [n_demos, T], distance [n_demos], fitness [])`: the demonstrations
      `alignment_fitness` draws with `key` (the same `jax.random.choice`), the frame of each
      nearest (cosine) to each robot frame, the alignment distance to each
      (`alignment_distance`) and `alignment_fitness` itself, which the host logged.
    """
    from cia_jax.adapt.reward import alignment_fitness, embed_batch
    from cia_jax.align.losses import normalize
    from cia_jax.align.selection import alignment_distance
    from cia_jax.priors.resample import resample_batch

    idx = jax.random.choice(key, z_human.shape[0], (n_demos,), replace=n_demos > z_human.shape[0])
    seen = robot if resample is None else resample_batch(robot, *resample)
    z = embed_batch(params, seen, config)[0]  # [T', D]
    a = normalize(z)

    def one(zh, mh):
        cos = jnp.where(mh[None, :], a @ normalize(zh).T, -jnp.inf)
        return jnp.argmax(cos, axis=1), alignment_distance(z, zh, seen.mask[0], mh)

    nn, dist = jax.vmap(one)(z_human[idx], mask_human[idx])
    if resample is not None:  # robot frame t is at t / robot_hz: the resampled frame there
        t = jnp.arange(robot.mask.shape[1]) * (resample[1] / resample[0])
        nn = nn[:, jnp.clip(jnp.round(t).astype(jnp.int32), 0, z.shape[0] - 1)]
    fit = alignment_fitness(
        params, robot, z_human, mask_human, key, config, n_demos, distance, resample
    )[0]
    return idx, nn, dist, fit


def align(learned, robot, key: jax.Array, n_demos: int, distance: str = "two_sided") -> dict:
    """Nearest-neighbour alignment of one logged execution with the reward's demonstrations.

    Args:
      learned: `cia_jax.adapt.host.Learned` (IAAformer, human embeddings `[H, T_h, D]`).
      robot: the execution's `Priors` (unpadded, `T` frames) as logged.
      key: the trial's reward key (`reward_key`).
      n_demos: demonstrations the reward averages over.
      distance: the reward's distance (`AdaptConfig.reward`).

    Returns:
      dict with `demo` (index of the closest of the reward's demonstrations), `nn` `[T]` its
      frame nearest to each robot frame, `distance` to it, `demos` and `reward` (the fitness
      `alignment_fitness` gives, which the host logged).
    """
    from cia_jax.kinematics.rotations import unwrap_axis_angle
    from cia_jax.priors.format import pad_batch

    batch = pad_batch([robot])
    batch = batch.replace(wrist_rot=jax.vmap(unwrap_axis_angle)(batch.wrist_rot))
    lr = learned
    idx, nn, dist, fit = jax.device_get(
        nearest_frames(
            lr.iaa_params,
            batch,
            lr.z_human,
            lr.mask_human,
            key,
            lr.iaa_config,
            n_demos,
            distance,
            lr.reward_resample,
        )
    )
    b = int(np.argmin(dist))
    return {
        "demo": int(idx[b]),
        "nn": np.asarray(nn[b]),
        "distance": float(dist[b]),
        "demos": [int(h) for h in idx],
        "reward": float(fit),
    }


@functools.cache
def _font(size: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=size)


def _skeleton_edges() -> list[tuple[int, int]]:
    """Stick-figure edges between keypoint indices of the synthetic priors (SMPL-X body
    joints reordered so that index 0 is the right wrist, `cia_jax.priors.synthetic`)."""
    from cia_jax.priors.kinematics import PARENTS
    from cia_jax.priors.synthetic import _KEYPOINT_ORDER

    where = {int(j): i for i, j in enumerate(_KEYPOINT_ORDER)}
    return [(where[j], where[p]) for j, p in enumerate(PARENTS) if p >= 0]


def human_panel(human, frame: int, caption: str) -> np.ndarray:
    """`[FRAME_H, FRAME_W, 3]` uint8 drawing of frame `frame` of a human demonstration
    (`Priors`, unpadded): the body's 2D keypoints as a stick figure, the object box, the
    right wrist red while in contact. Coordinates are the priors' normalised image ones."""
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (FRAME_W, FRAME_H), (245, 245, 240))
    dr = ImageDraw.Draw(img)
    kp = np.asarray(human.keypoints_2d[frame]) * [FRAME_W, FRAME_H]
    box = np.asarray(human.object_box[frame]) * [FRAME_W, FRAME_H, FRAME_W, FRAME_H]
    dr.rectangle([box[0], box[1], box[2], box[3]], outline=(40, 120, 40), width=2)
    if kp.shape[0] > 1:
        for i, j in _skeleton_edges():
            if max(i, j) < kp.shape[0]:
                dr.line([tuple(kp[i]), tuple(kp[j])], fill=(60, 60, 160), width=3)
    touch = float(np.asarray(human.contact[frame])) > 0.5
    x, y = kp[0]
    dr.ellipse([x - 5, y - 5, x + 5, y + 5], fill=(220, 30, 30) if touch else (250, 170, 0))
    dr.text((6, FRAME_H - 20), caption, fill=(20, 20, 20), font=_font(13))
    return np.asarray(img)


def robot_frame(image: np.ndarray, robot, t: int) -> np.ndarray:
    """The rendered view with the logged priors of row `t` drawn on: tool point and box."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(image)
    dr = ImageDraw.Draw(img)
    box = np.asarray(robot.object_box[t]) * [FRAME_W, FRAME_H, FRAME_W, FRAME_H]
    dr.rectangle([box[0], box[1], box[2], box[3]], outline=(40, 220, 40), width=2)
    x, y = np.asarray(robot.keypoints_2d[t, 0]) * [FRAME_W, FRAME_H]
    touch = float(np.asarray(robot.contact[t])) > 0.5
    dr.ellipse(
        [x - 5, y - 5, x + 5, y + 5], outline=(255, 40, 40) if touch else (255, 190, 0), width=2
    )
    return np.asarray(img)


def compose(left: np.ndarray, right: np.ndarray, header: str) -> np.ndarray:
    """`[HEADER_H + FRAME_H, 2 * FRAME_W, 3]` frame: a text strip over the two panels."""
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (2 * FRAME_W, HEADER_H + FRAME_H), (25, 25, 30))
    img.paste(Image.fromarray(left), (0, HEADER_H))
    img.paste(Image.fromarray(right), (FRAME_W, HEADER_H))
    ImageDraw.Draw(img).text((8, 8), header, fill=(235, 235, 235), font=_font(15))
    return np.asarray(img)


def replay_frames(
    task: str, scene, substeps: int, traj, delay: int, every: int = EVERY, start_q=None
):
    """Replays `traj [steps, 7]` (as executed: after `robot_command`) on `scene`, the
    `(layout, MjModel)` of `SimRobot.true_scene`, with the logged actuation `delay`, from the
    logged start joints `start_q [6]` (None: the start branch of `traj`); returns
    `(images [N, H, W, 3], periods [N], RolloutResult)`, one image per `every`-th period."""
    import mujoco

    from cia_jax.sim.rollout import rollout_c

    true, mj = scene
    renderer = mujoco.Renderer(mj, FRAME_H, FRAME_W)
    images, periods = [], []
    off = (
        mujoco.mjtRndFlag.mjRND_SHADOW,
        mujoco.mjtRndFlag.mjRND_REFLECTION,
        mujoco.mjtRndFlag.mjRND_SKYBOX,
    )

    def grab(t, d):
        if t % every == 0:
            renderer.update_scene(d, camera="scene_cam")
            for f in off:
                renderer.scene.flags[f] = False
            images.append(renderer.render().copy())
            periods.append(t)

    try:
        res = rollout_c(
            task,
            true,
            jnp.asarray(traj, jnp.float32),
            substeps,
            mj=mj,
            ctrl_delay=delay,
            on_period=grab,
            q0=start_q,
        )
    finally:
        renderer.close()
    return np.stack(images), np.asarray(periods), res


def encode(path: Path, frames: np.ndarray, fps: float) -> None:
    """Writes `frames [N, H, W, 3]` uint8 as an H.264 MP4 at `path`, atomically."""

    tmp = path.with_name(f".{path.stem}.tmp.mp4")
    # imageio-ffmpeg starts ffmpeg with fork + exec; JAX's warning about forking a threaded
    # process is about a child that keeps running Python, which this one does not.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        _encode(tmp, frames, fps)
    os.replace(tmp, path)


def _encode(tmp: Path, frames: np.ndarray, fps: float) -> None:
    import imageio.v2 as imageio

    with imageio.get_writer(
        tmp,
        fps=fps,
        codec="libx264",
        pixelformat="yuv420p",
        quality=7,
        macro_block_size=16,
        ffmpeg_log_level="error",
        output_params=["-preset", "veryfast"],
    ) as w:
        for f in frames:
            w.append_data(f)


def _write_png(path: Path, image: np.ndarray) -> None:
    from PIL import Image

    tmp = path.with_name(f".{path.stem}.tmp.png")
    Image.fromarray(image).save(tmp)
    os.replace(tmp, path)


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1))
    os.replace(tmp, path)


def policy_records(log, iterations: int, trial: int) -> list[tuple[int, dict]]:
    """`[(iteration, record)]` of the trial's logged policy executions, in order."""
    ids = [(0, f"t{trial:03d}/init")] + [
        (i, f"t{trial:03d}/i{i}/policy") for i in range(1, iterations + 1)
    ]
    return [(i, log.get(r)) for i, r in ids if log.get(r) is not None]


def video_name(trial: int, iteration: int) -> str:
    return f"trial{trial:03d}_iter{iteration}.mp4"


def write_videos(
    cfg,
    workdir: Path,
    learned,
    humans: list,
    hardware: str = "sim",
    say=print,
    every: int = EVERY,
    trials: int | None = None,
) -> float:
    """Renders the logged policy executions of the first `trials` trials (None: all) of the run
    in `workdir` (see the module docstring); returns the seconds spent. `humans` are the run's
    human demonstrations (the priors `learned.z_human` embeds, unpadded)."""
    from cia_jax import seeds
    from cia_jax.adapt.log import ExecutionLog
    from cia_jax.hardware.sim_robot import SimRobot
    from cia_jax.priors.format import priors_from_arrays
    from cia_jax.sim import model as sim_model
    from cia_jax.tasks import robot_command

    t0 = time.time()
    if hardware != "sim":
        say(
            f"[video] skipped: executions on --hardware {hardware} cannot be replayed in simulation"
        )
        return 0.0
    out = Path(workdir) / "videos"
    out.mkdir(parents=True, exist_ok=True)
    index_path = out / "index.json"
    index = json.loads(index_path.read_text()) if index_path.exists() else {"videos": []}
    done = {v["file"]: v for v in index["videos"] if (out / v["file"]).exists()}
    log = ExecutionLog(Path(workdir) / "executions.jsonl")
    substeps = cfg.sim.substeps
    robot = SimRobot(cfg.task, substeps=substeps, seed=seeds.stream_seed(cfg.seed, "robot"))
    dt = substeps * sim_model.TIMESTEP  # the robot as `pipeline.make_adapter` makes it
    fps = 1.0 / (every * dt)
    entries, n_new, frames_new = [], 0, 0
    spent = dict.fromkeys(("scene", "replay_render", "align", "draw", "encode"), 0.0)
    for trial in range(cfg.trials if trials is None else min(trials, cfg.trials)):
        recs = policy_records(log, cfg.adapt.iterations, trial)
        todo = [(i, r) for i, r in recs if video_name(trial, i) not in done and r.get("priors")]
        entries += [done[video_name(trial, i)] for i, _ in recs if video_name(trial, i) in done]
        if not todo:
            continue
        layout = trial_layout(cfg.task, cfg.seed, trial)
        key = reward_key(cfg.seed, trial)
        tic = time.time()
        true, mj, _ = robot.true_scene(layout)  # the scene every execution of the trial ran in
        spent["scene"] += time.time() - tic
        for it, rec in todo:
            logged = priors_from_arrays(
                {k: np.asarray(v, np.float32) for k, v in rec["priors"].items()},
                f"execution {rec['id']}",
            )
            traj = robot_command(cfg.task, np.asarray(rec["trajectory"], np.float32))
            delay = int(rec.get("info", {}).get("delay_steps", 0))
            tic = time.time()
            start_q = rec.get("start_q")
            images, periods, res = replay_frames(
                cfg.task,
                (true, mj),
                substeps,
                traj,
                delay,
                every,
                None if start_q is None else np.asarray(start_q, np.float32),
            )
            spent["replay_render"] += time.time() - tic
            tic = time.time()
            al = align(
                learned,
                logged,
                key,
                cfg.adapt.reward_demos,
                cfg.adapt.reward,
            )
            spent["align"] += time.time() - tic
            tic = time.time()
            human = humans[al["demo"]]
            label = "no iteration, G(v_init)" if it == 0 else f"iteration {it} policy"
            ok = "yes" if rec["success"] else "no"
            frames = []
            for img, t in zip(images, periods, strict=True):
                h = int(al["nn"][t])
                head = (
                    f"{cfg.task}  trial {trial}  {label}  reward {rec['reward']:+.3f}  success {ok}"
                    f"  t {(t + 1) * dt:.2f} s"
                )
                cap = f"human demo {al['demo']}, frame {h + 1}/{human.length} (nearest)"
                frames.append(
                    compose(robot_frame(img, logged, t), human_panel(human, h, cap), head)
                )
            frames = np.stack(frames)
            spent["draw"] += time.time() - tic
            tic = time.time()
            name = video_name(trial, it)
            encode(out / name, frames, fps)
            poster = name.replace(".mp4", ".png")  # the middle frame, shown before playing
            _write_png(out / poster, frames[len(frames) // 2])
            spent["encode"] += time.time() - tic
            err = float(
                np.max(np.abs(np.asarray(res.priors.wrist_pos) - np.asarray(logged.wrist_pos)))
            )
            entries.append(
                {
                    "file": name,
                    "trial": trial,
                    "iteration": it,
                    "execution": rec["id"],
                    "reward": rec["reward"],
                    "success": rec["success"],
                    "reward_replayed": al["reward"],
                    "success_replayed": bool(res.success),
                    "replay_max_tcp_err_m": err,
                    "human_demo": al["demo"],
                    "reward_demos": al["demos"],
                    "frames": int(frames.shape[0]),
                    "width": int(frames.shape[2]),
                    "height": int(frames.shape[1]),
                    "fps": fps,
                    "poster": poster,
                }
            )
            if err > 1e-3 or bool(res.success) != bool(rec["success"]):
                say(
                    f"[video] warning: {name}: the replay differs from the execution "
                    f"(tcp {err * 1000:.1f} mm, success {bool(res.success)} vs {rec['success']})"
                )
            n_new += 1
            frames_new += int(frames.shape[0])
    entries.sort(key=lambda v: (v["trial"], v["iteration"]))
    seconds = time.time() - t0
    prev = index.get("render_s", 0.0) if done else 0.0
    _write_json(
        index_path,
        {
            "videos": entries,
            "render_s": round(prev + seconds, 2),
            "every": every,
            "renderer": os.environ.get("MUJOCO_GL", ""),
            "last_call_s": {k: round(v, 2) for k, v in spent.items()},
        },
    )
    say(
        f"[video] {n_new} new videos ({frames_new} frames of {2 * FRAME_W}x{HEADER_H + FRAME_H}), "
        f"{len(entries)} in {out} ({seconds:.1f} s: "
        + ", ".join(f"{k} {v:.1f}" for k, v in spent.items())
        + ")"
    )
    return seconds


__all__ = [
    "write_videos",
    "replay_frames",
    "nearest_frames",
    "align",
    "reward_key",
    "trial_layout",
    "encode",
]
