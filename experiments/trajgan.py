"""TrajGAN on one task: train, measure, and draw the paper's Fig. 9 / Fig. 10 style figures.

    python -m experiments.trajgan TASK [--quick] --out DIR [--videos N] [--data NPZ]

Writes to DIR: `trajgan_TASK_generated.png` (human vs generated trajectories and GAN inversion
results with their targets), `trajgan_TASK_edit.png` (edits along the top three semantic
directions at increasing beta, and the contact point against beta), `trajgan_TASK.json`
(config and measured numbers), and under `DIR/trajgan_TASK/` the data cache, the resumable
training checkpoints and the saved params.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from cia_jax.tasks import TASKS, check_task  # noqa: E402
from cia_jax.trajgan.contact import contact_point  # noqa: E402
from cia_jax.trajgan.directions import edit, fc_matrix, semantic_directions  # noqa: E402
from cia_jax.trajgan.inversion import accepted, invert  # noqa: E402
from cia_jax.trajgan.metrics import trajectory_mmd_test  # noqa: E402
from cia_jax.trajgan.model import TrajGANConfig  # noqa: E402
from cia_jax.trajgan.train import config_to_dict, generate, save_params, train  # noqa: E402


def load_data(
    task: str, videos: int, cache: Path, data_path: str | None
) -> tuple[np.ndarray, np.ndarray]:
    """`[N, 64, 7]` human trajectories and `[N, 3]` task contact targets (cached as npz)."""
    path = Path(data_path) if data_path else cache
    if path.is_file():
        z = np.load(path)
        return z["data"], z["target"]
    if data_path:
        raise SystemExit(f"--data {data_path}: file not found")
    from cia_jax.priors.format import priors_from_arrays
    from cia_jax.priors.synthetic import generate_arrays
    from cia_jax.trajgan.data import trajectories_from_priors

    arrays = generate_arrays(task, videos, 0)
    pri = [priors_from_arrays({k: v for k, v in a.items() if k != "target"}) for a in arrays]
    data = np.asarray(trajectories_from_priors(pri, 64))
    target = np.stack([a["target"] for a in arrays])
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, data=data, target=target)
    return data, target


def _points(ax, tau, contact, alpha=1.0):
    ax.plot(tau[:, 0], tau[:, 1], tau[:, 2], lw=1.0, alpha=alpha, color="0.35")
    ax.scatter(*tau[0, :3], color="red", s=10)
    ax.scatter(*contact, color="green", s=10)
    ax.scatter(*tau[-1, :3], color="blue", s=10)


def _axes3d(fig, pos, title, box):
    ax = fig.add_subplot(*pos, projection="3d")
    ax.set_title(title, fontsize=9)
    ax.set_xlim(box[0][0], box[1][0])
    ax.set_ylim(box[0][1], box[1][1])
    ax.set_zlim(box[0][2], box[1][2])
    ax.set_xlabel("x (m)", fontsize=7)
    ax.set_ylabel("y (m)", fontsize=7)
    ax.set_zlabel("z (m)", fontsize=7)
    ax.tick_params(labelsize=6)
    return ax


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("task", help=f"one of {', '.join(TASKS)}")
    ap.add_argument("--quick", action="store_true", help="quick config (about a minute of CPU)")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--videos", type=int, default=600, help="synthetic human videos to generate")
    ap.add_argument("--data", default=None, help="npz with `data [N,64,7]` and `target [N,3]`")
    args = ap.parse_args(argv)
    try:
        task = check_task(args.task)
    except ValueError as e:
        raise SystemExit(str(e)) from None
    out = Path(args.out)
    work = out / f"trajgan_{task}"
    work.mkdir(parents=True, exist_ok=True)
    config = TrajGANConfig.quick() if args.quick else TrajGANConfig()

    data, targets = load_data(task, args.videos, work / "data.npz", args.data)
    n_train = len(data) * 3 // 4
    tr, held = jnp.asarray(data[:n_train]), jnp.asarray(data[n_train:])
    t0 = time.perf_counter()
    params = train(config, tr, jax.random.key(0), workdir=work / "train")
    train_s = time.perf_counter() - t0
    save_params(work / "params", params)

    gen_fn = jax.jit(jax.vmap(lambda v: generate(params, v)))
    gen = np.asarray(gen_fn(jax.random.normal(jax.random.key(1), (held.shape[0], 8))))
    mmd = {
        k: float(v)
        for k, v in trajectory_mmd_test(gen, held, params.norm.mean, params.norm.std).items()
    }
    c_held = np.asarray(jax.vmap(contact_point)(held))
    c_gen = np.asarray(jax.vmap(contact_point)(jnp.asarray(gen)))
    offset = c_held - targets[n_train:]

    # Inversion: held-out human contact points (inside) and far targets (outside).
    far = c_held[:64] + np.array([0.35, 0.0, 0.25])
    inv_targets = jnp.asarray(np.concatenate([c_held, far]), jnp.float32)
    jax.block_until_ready(invert(params, inv_targets, jax.random.key(2)))  # compile
    t0 = time.perf_counter()
    res = jax.block_until_ready(invert(params, inv_targets, jax.random.key(3)))
    inv_s = time.perf_counter() - t0
    n_in = len(c_held)
    loss, acc = np.asarray(res.loss), np.asarray(accepted(res.confidence))
    # Inversion with the task targets (object / handle / board points) as VE.
    res_task = invert(params, jnp.asarray(targets[n_train:], jnp.float32), jax.random.key(4))
    metrics = dict(
        task=task,
        config=config_to_dict(config),
        n_train=int(n_train),
        n_held=int(len(held)),
        train_seconds=train_s,
        mmd=mmd,
        contact_mean_human=c_held.mean(0).tolist(),
        contact_std_human=c_held.std(0).tolist(),
        contact_mean_gen=c_gen.mean(0).tolist(),
        contact_std_gen=c_gen.std(0).tolist(),
        human_contact_minus_task_target_mean=offset.mean(0).tolist(),
        inversion_seconds=inv_s,
        inversion_targets=int(len(inv_targets)),
        inside_success_rate=float(np.mean(loss[:n_in] <= 0.02)),
        inside_accept_rate=float(np.mean(acc[:n_in])),
        outside_reject_rate=float(np.mean(~acc[n_in:])),
        inside_median_loss=float(np.median(loss[:n_in])),
        mean_steps=float(np.mean(res.steps)),
        task_target_success_rate=float(np.mean(np.asarray(res_task.loss) <= 0.02)),
        task_target_median_loss=float(np.median(np.asarray(res_task.loss))),
    )

    # Figure 9 style: human | generated | inversion (orange = target VE).
    pos = np.concatenate([data[..., :3].reshape(-1, 3), far], axis=0)
    box = (np.percentile(pos, 0.5, axis=0) - 0.02, np.percentile(pos, 99.5, axis=0) + 0.02)
    fig = plt.figure(figsize=(13, 4.4))
    ax = _axes3d(fig, (1, 3, 1), f"{task}: human (held-out)", box)
    for i in range(8):
        _points(ax, np.asarray(held[i]), c_held[i])
    ax = _axes3d(fig, (1, 3, 2), "TrajGAN samples", box)
    for i in range(8):
        _points(ax, gen[i], c_gen[i])
    far_conf = ", ".join(f"{float(x):.3f}" for x in res.confidence[n_in : n_in + 3])
    ax = _axes3d(fig, (1, 3, 3), f"GAN inversion (orange: VE)\nfar targets: conf {far_conf}", box)
    pick = list(range(6))
    inv_tau = np.asarray(gen_fn(res.v[jnp.asarray(pick)]))
    for j, i in enumerate(pick):
        _points(ax, inv_tau[j], np.asarray(contact_point(jnp.asarray(inv_tau[j]))))
        ax.scatter(*np.asarray(inv_targets[i]), color="orange", s=25, marker="*")
        ax.text(*np.asarray(inv_targets[i]), f"{float(res.confidence[i]):.3f}", fontsize=6)
    fig.suptitle("red: start, green: contact, blue: end; numbers: success confidence", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / f"trajgan_{task}_generated.png", dpi=130)
    plt.close(fig)

    # Figure 10 style: edits along the top three directions at increasing beta.
    dirs = semantic_directions(fc_matrix(params), 3)
    betas = np.array([0.0, 0.5, 1.0, 1.5])
    v0 = res.v[0]
    fig = plt.figure(figsize=(13, 9.5))
    edits = {}
    for k in range(3):
        taus = np.asarray(gen_fn(jax.vmap(lambda b, k=k: edit(v0, dirs[k], b))(jnp.asarray(betas))))
        cs = np.asarray(jax.vmap(contact_point)(jnp.asarray(taus)))
        edits[f"n{k + 1}"] = cs.tolist()
        for j, b in enumerate(betas):
            ax = _axes3d(fig, (3, 5, 5 * k + j + 1), f"n{k + 1}, beta={b:.1f}", box)
            _points(ax, taus[j], cs[j])
        fine = np.linspace(0.0, 1.5, 16)
        cf = np.asarray(
            jax.vmap(lambda b, k=k: contact_point(generate(params, edit(v0, dirs[k], b))))(
                jnp.asarray(fine)
            )
        )
        ax = fig.add_subplot(3, 5, 5 * k + 5)
        for d, name in enumerate("xyz"):
            ax.plot(fine, cf[:, d] - cf[0, d], label=name)
        ax.set_xlabel("beta", fontsize=7)
        ax.set_ylabel("contact shift (m)", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.legend(fontsize=6)
    fig.suptitle(f"{task}: editing v + beta n_k along the top-3 semantic directions", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / f"trajgan_{task}_edit.png", dpi=120)
    plt.close(fig)
    metrics["edit_contacts"] = edits
    (out / f"trajgan_{task}.json").write_text(json.dumps(metrics, indent=1))
    print(
        json.dumps(
            {k: v for k, v in metrics.items() if k not in ("config", "edit_contacts")}, indent=1
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
