"""Write synthetic human-demonstration priors files.

python -m experiments.make_data TASK --n N --out DIR [--seed S] [--plot]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cia_jax.priors.format import save_priors
from cia_jax.priors.synthetic import EXTRA_KEYS, FPS, generate_arrays
from cia_jax.tasks import TASKS


def plot_videos(videos: list[dict], task: str, path: Path) -> Path:
    """PNG of a few wrist trajectories (3 views) and object boxes over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 4, figsize=(16, 4))
    for v in videos[:6]:
        p = v["wrist_pos"]
        ax[0].plot(p[:, 0], p[:, 1])
        ax[1].plot(p[:, 0], p[:, 2])
        ax[2].plot(p[:, 2], label=None)
        b = v["object_box"]
        ax[3].plot((b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2)
        ax[0].plot(*v["target"][:2], "kx")
        ax[1].plot(v["target"][0], v["target"][2], "kx")
    ax[0].set(title=f"{task}: wrist x-y (anchor frame, m)", xlabel="x forward", ylabel="y left")
    ax[1].set(title="wrist x-z", xlabel="x forward", ylabel="z up")
    ax[2].set(title="wrist height over time", xlabel="frame", ylabel="z (m)")
    ax[3].set(title="object box centre (image)", xlabel="u", ylabel="v")
    ax[3].invert_yaxis()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.make_data", description=__doc__.splitlines()[0]
    )
    ap.add_argument("task", help=f"one of: {', '.join(TASKS)}")
    ap.add_argument("--n", type=int, default=32, help="number of videos")
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plot", action="store_true", help="also write a PNG of a few trajectories")
    args = ap.parse_args(argv)
    if args.task not in TASKS:
        print(
            f"error: unknown task '{args.task}'; valid tasks: {', '.join(TASKS)}", file=sys.stderr
        )
        return 2
    if args.n < 1:
        print(f"error: --n must be >= 1, got {args.n}", file=sys.stderr)
        return 2
    videos = generate_arrays(args.task, args.n, args.seed)
    for i, v in enumerate(videos):
        arrays = {k: a for k, a in v.items() if k not in EXTRA_KEYS}
        save_priors(
            args.out / f"{args.task}_{args.seed:04d}_{i:05d}.npz",
            arrays,
            task=args.task,
            source=f"synthetic:seed={args.seed}:video={i}",
            fps=FPS,
        )
    print(f"wrote {len(videos)} {args.task} priors files to {args.out}")
    if args.plot:
        print(f"wrote {plot_videos(videos, args.task, args.out / f'{args.task}_trajectories.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
