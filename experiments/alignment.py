"""Tables II-IV and Fig. 8 of the paper on held-out synthetic videos of one task.

python -m experiments.alignment TASK [--quick] [--seeds 3] [--workdir DIR] [--methods a,b]
       [--set field=value ...]

Generates (once, cached under `DIR/data`) `n_train + n_val` synthetic demonstrations of the
task, trains every method of Table II (TCC, LAV, CASA, IAAformer), the loss-coefficient rows
of Table III and the ablations of Table IV for each seed (resuming finished or interrupted
runs), evaluates the frozen encoders on the held-out videos, and writes `DIR/results.json`,
`DIR/tables.md` (mean +- std over seeds) and `DIR/fig8_alignment.png` (alignment matrices
between two held-out videos without and with action augmentation).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from cia_jax.align import augment, peers
from cia_jax.align import train as align_train
from cia_jax.priors.format import PriorsError, load_folder, save_priors
from cia_jax.tasks import check_task

METRICS = ("phase_class", "phase_progression", "kendalls_tau")
TABLE_III = ("iaa_w631", "iaa_w551", "iaa")  # (0.6,0.3,0.01), (0.5,0.5,0.01), (0.3,0.6,0.01)
PRIMARY = ("iaa", "tcc")  # the acceptance comparison, always over --seeds
ALL_METHODS = tuple(dict.fromkeys(peers.TABLE_II + TABLE_III + peers.TABLE_IV))


def load_or_make_data(task: str, n: int, seed: int, folder: Path):
    """`n` synthetic videos of `task`, generated once and cached as priors files in `folder`."""
    try:
        videos, _, _ = load_folder(folder)
        if len(videos) == n:
            return videos
    except PriorsError:
        pass
    from cia_jax.priors.synthetic import generate_videos

    videos = generate_videos(task, n, seed)
    for k, v in enumerate(videos):
        save_priors(folder / f"{task}_{k:03d}.npz", v, task=task, source="synthetic")
    return videos


def _parse_sets(items) -> dict:
    """`field=value` / `model.field=value` / `aug.field=value` overrides (JSON values)."""
    out, nested = {}, {"model": {}, "aug": {}}
    for item in items or ():
        key, _, value = item.partition("=")
        if not value:
            raise SystemExit(f"--set {item!r}: expected field=value")
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        group, _, field = key.rpartition(".")
        if group and group not in nested:
            raise SystemExit(f"--set {item!r}: only model.* and aug.* fields are nested")
        (nested[group] if group else out)[field] = parsed
    return out, nested


def make_config(quick: bool, task: str, sets) -> align_train.TrainConfig:
    flat, nested = _parse_sets(sets)
    cfg = align_train.get_config(quick=quick, task=task, **flat)
    return dataclasses.replace(
        cfg,
        model=dataclasses.replace(cfg.model, **nested["model"]),
        aug=dataclasses.replace(cfg.aug, **nested["aug"]),
    )


def aggregate(runs: dict[str, list[dict]]) -> dict[str, dict]:
    """Per method: mean and std (over seeds) of every metric."""
    out = {}
    for name, results in runs.items():
        out[name] = {
            k: {
                "mean": float(np.mean([r[k] for r in results])),
                "std": float(np.std([r[k] for r in results])),
            }
            for k in results[0]
        }
        out[name]["seeds"] = len(results)
    return out


def _row(task: str, name: str, agg: dict, first: bool) -> str:
    m = peers.get_method(name)
    cells = [
        f"{agg['phase_class']['mean']:.2f} ± {agg['phase_class']['std']:.2f}",
        f"{agg['phase_progression']['mean']:.4f} ± {agg['phase_progression']['std']:.4f}",
        f"{agg['kendalls_tau']['mean']:.4f} ± {agg['kendalls_tau']['std']:.4f}",
    ]
    cells.append(str(agg["seeds"]))
    return f"| {task if first else ''} | {m.label} | {m.input_type} | " + " | ".join(cells) + " |"


def tables_markdown(task: str, agg: dict) -> str:
    """Markdown in the layout of Tables II, III and IV (mean ± std over seeds, n = seeds)."""
    head = (
        "| Task | Method | Input Type | Phase Class (%) | Phase Progression | Kendall's Tau | n |"
    )
    rule = "| --- | --- | --- | --- | --- | --- | --- |"
    lines = [f"Held-out synthetic videos of `{task}`, mean ± std over n training seeds.", ""]
    for title, names in (
        ("Table II: comparison with prior temporal alignment methods", peers.TABLE_II),
        ("Table III: loss coefficients (gamma_tcc, gamma_hic, gamma_mon)", TABLE_III),
        ("Table IV: ablations of IAAformer", peers.TABLE_IV),
    ):
        rows = [n for n in names if n in agg]
        if not rows:
            continue
        lines += [f"**{title}**", "", head, rule]
        for k, n in enumerate(rows):
            row = _row(task, n, agg[n], k == 0)
            if title.startswith("Table III"):
                g = peers.get_method(n).weights
                row = row.replace(
                    f"| {peers.get_method(n).label} |", f"| {peers.get_method(n).label} {g} |"
                )
            lines.append(row)
        lines.append("")
    return "\n".join(lines)


def plot_alignment(cfg, workdir: Path, val_videos, path: Path) -> None:
    """Fig. 8: for each frame of sequence 2, the most similar frame of sequence 1 (set to 1;
    similarities below 0.3 set to 0), without and with action augmentation of sequence 1."""
    import jax
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cia_jax.align.losses import normalize

    state = align_train.train(cfg, workdir, [])  # restores the finished run, trains nothing
    mcfg = peers.get_method(cfg.method).model_config(cfg.model)
    seq1, seq2 = val_videos[0], val_videos[1]
    aug_cfg = dataclasses.replace(cfg.aug, p_swap=0.0)
    seq1_aug = augment.action_augment(jax.random.key(7), seq1, seq2, aug_cfg)
    fig, axes = plt.subplots(1, 2, figsize=(9, 4))
    for ax, s1, title in ((axes[0], seq1, "original"), (axes[1], seq1_aug, "action augmentation")):
        z1, z2 = align_train.embed_videos(state.params, mcfg, [s1, seq2])
        sim = np.asarray(normalize(z2) @ normalize(z1).T)  # [T2, T1]
        shown = np.where(sim < 0.3, 0.0, sim)
        shown[np.arange(len(sim)), np.argmax(sim, axis=1)] = 1.0
        ax.imshow(shown, cmap="viridis", aspect="auto", origin="lower", vmin=0, vmax=1)
        ax.set_xlabel("sequence 1 frame")
        ax.set_ylabel("sequence 2 frame")
        ax.set_title(f"{cfg.task}: {title}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("task")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument(
        "--peer-seeds", type=int, default=None, help="seeds of the methods other than iaa/tcc"
    )
    ap.add_argument("--workdir", default=None)
    ap.add_argument("--methods", default=",".join(ALL_METHODS))
    ap.add_argument("--set", action="append", help="TrainConfig override: [model.|aug.]field=value")
    args = ap.parse_args(argv)
    from experiments.pipeline import enable_compilation_cache

    # Seeds differ only in PRNG keys, so their programs are identical: reuse compilations.
    enable_compilation_cache()
    try:
        task = check_task(args.task)
        methods = [peers.get_method(m).name for m in args.methods.split(",") if m]
    except ValueError as e:
        sys.exit(str(e))
    workdir = Path(args.workdir or f"runs/alignment/{task}{'_quick' if args.quick else ''}")
    base = make_config(args.quick, task, args.set)
    videos = load_or_make_data(task, base.n_train + base.n_val, base.data_seed, workdir / "data")
    train_v, val_v = videos[: base.n_train], videos[base.n_train :]
    runs: dict[str, list[dict]] = {}
    for name in methods:
        n_seeds = args.seeds if name in PRIMARY or args.peer_seeds is None else args.peer_seeds
        for seed in range(n_seeds):
            cfg = dataclasses.replace(base, method=name, seed=seed)
            run_dir = workdir / name / f"seed{seed}"
            done = run_dir / "eval.json"
            if done.exists() and json.loads((run_dir / "config.json").read_text()) == cfg.to_dict():
                result = json.loads(done.read_text())
            else:
                result = align_train.train_and_evaluate(cfg, run_dir, train_v, val_v)
            runs.setdefault(name, []).append(result)
            print(name, seed, {k: round(result[k], 4) for k in METRICS}, flush=True)
    agg = aggregate(runs)
    out = {
        "task": task,
        "config": base.to_dict(),
        "seeds": args.seeds,
        "runs": runs,
        "summary": agg,
    }
    (workdir / "results.json").write_text(json.dumps(out, indent=1))
    (workdir / "tables.md").write_text(tables_markdown(task, agg))
    if "iaa" in methods:
        cfg = dataclasses.replace(base, method="iaa", seed=0)
        plot_alignment(cfg, workdir / "iaa" / "seed0", val_v, workdir / "fig8_alignment.png")
    print(tables_markdown(task, agg))
    return out


if __name__ == "__main__":
    main()
