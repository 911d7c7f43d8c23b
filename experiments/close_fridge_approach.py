"""Does the way to the handle decide close_fridge? The scripted closing after an approach
from the rest pose, performed by the robot in MuJoCo C.

python -m experiments.close_fridge_approach [--layouts N] [--out DIR]

Per novel layout of the trial stream (`experiments.trials.novel_layout`, default config): the
scripted reference (`Task.reference`, 48 rows, starting at the pre-grasp pose on the handle's
outer side) after a 16-row min-jerk approach from the mean rest pose (`tasks.HOME_RANGES`),
the hand already oriented as at the pre-grasp pose and open; the approach goes straight, or
along the two legs through the demonstrator's waypoint (`Fridge.demo_object(layout)["via"]`,
`tasks.motion.two_legs`, as `priors.synthetic` moves the demonstrator's hand). The reference
alone (64 rows, no approach) for comparison. Prints the success rate and how often the door was
swung open (its angle 0.1 rad above the start at some row) per variant; writes
`OUT/close_fridge_approach.json` with `--out`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

TASK = "close_fridge"
APPROACH_ROWS = 16


def approach_then_reference(layout, home: np.ndarray, via: np.ndarray | None) -> np.ndarray:
    """`[APPROACH_ROWS + 48, 7]`: the approach from `home` (through `via`, if given), then the
    scripted reference of `layout`."""
    from cia_jax.tasks import get, motion

    ref = np.asarray(get(TASK).reference(layout, 48))
    pre = ref[0, :3]
    s = np.asarray(motion.min_jerk(np.linspace(0.0, 1.0, APPROACH_ROWS + 1)[:-1]))[:, None]
    if via is None:
        pos = home + (pre - home) * s
    else:
        pos = np.asarray(motion.two_legs(home, via, pre, s))
    rot = np.repeat(ref[:1, 3:6], APPROACH_ROWS, 0)
    approach = np.concatenate([pos, rot, np.zeros((APPROACH_ROWS, 1))], axis=1)
    return np.concatenate([approach, ref], axis=0).astype(np.float32)


def run(layouts: int) -> dict:
    from cia_jax.sim import rollout
    from cia_jax.tasks import HOME_RANGES, get
    from experiments import configs
    from experiments.trials import novel_layout

    t, cfg = get(TASK), configs.get_config(TASK, False)
    lays = [novel_layout(cfg, i) for i in range(layouts)]
    home = np.array([np.mean(HOME_RANGES[k]) for k in "xyz"], np.float32)
    variants = {
        "reference alone": [np.asarray(t.reference(lay, 64)) for lay in lays],
        "straight approach": [approach_then_reference(lay, home, None) for lay in lays],
        "approach through the waypoint": [
            approach_then_reference(lay, home, np.asarray(t.demo_object(lay)["via"]))
            for lay in lays
        ],
    }
    stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *lays)
    start = np.array([float(lay.angle) for lay in lays])
    out = {"layouts": layouts, "variants": {}}
    for name, trajs in variants.items():
        res = rollout.rollout_c_batch(TASK, stacked, jnp.asarray(np.stack(trajs)), cfg.sim.substeps)
        prog = np.asarray(res.progress)
        out["variants"][name] = {
            "success": float(np.asarray(res.success).mean()),
            "swung_open": float(np.mean(prog.max(axis=1) > start + 0.1)),
            "final_angle_median_rad": float(np.median(prog[:, -1])),
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.close_fridge_approach", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--layouts", type=int, default=30)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.layouts < 1:
        ap.error(f"--layouts {args.layouts}: must be at least 1")
    res = run(args.layouts)
    print("| approach | success | door swung open | final angle, median rad |")
    print("|---|---|---|---|")
    for name, r in res["variants"].items():
        print(
            f"| {name} | {r['success']:.2f} | {r['swung_open']:.2f} | "
            f"{r['final_angle_median_rad']:.2f} |"
        )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "close_fridge_approach.json").write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
