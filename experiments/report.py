"""The run report: `WORKDIR/report.html`, one self-contained page (no network access).
About 460 lines because the page carries its own CSS, tables and embedded figures, and each
figure is drawn from the run's files here rather than read from elsewhere.

    python -m experiments.report WORKDIR      # (re)writes WORKDIR/report.html

`experiments.run` writes it at the end of every run. It reads what the run left in the workdir
(`results.json`, `config.json`, `executions.jsonl`, `videos/index.json`) and shows the config,
the success table, the reward of every execution against its success per trial, the TS-CEM
elite statistics per iteration, the execution videos and the training curves. CSS is inline,
plots are PNG data URIs, videos are referenced by their path relative to the workdir (the page
is meant to be opened from the workdir, or served from it).

TS-CEM statistics come from the log alone: for each trial and iteration, the executed candidates
(`k`, `beta`, reward, success); the elites are the `adapt.elites` best-rewarded of them, and the
refit distribution (`mu_k`, `sigma_k`, `mu_beta`, `sigma_beta`) is `TSCEM.tell` of the library
applied to exactly those values, as the host loop did.
"""

from __future__ import annotations

import base64
import html
import io
import json
import os
import sys
from pathlib import Path

import numpy as np

LABELS = {
    "no_iteration": "CIA without iteration",
    "iteration_1": "CIA with 1 iteration",
    "iteration_2": "CIA with 2 iterations",
}

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:24px auto;
max-width:1320px;color:#1d1d1f;padding:0 16px}
h1{font-size:26px;margin-bottom:4px}h2{font-size:20px;margin-top:32px;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:8px 0;font-size:13px}
td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f3f3f3}
td.l,th.l{text-align:left}.ok{color:#17803d;font-weight:600}.no{color:#b3261e}
.muted{color:#666;font-size:13px}.grid{display:flex;flex-wrap:wrap;gap:12px}
figure{margin:0}figcaption{font-size:12px;color:#444;max-width:640px}
video{display:block;background:#000;width:640px;height:272px}
details{margin:6px 0}code{background:#f4f4f4;padding:1px 4px}
"""


def _esc(x) -> str:
    return html.escape(str(x))


def _table(header: list[str], rows: list[list], left: int = 1) -> str:
    th = "".join(
        f'<th class="{"l" if i < left else ""}">{_esc(h)}</th>' for i, h in enumerate(header)
    )
    body = "".join(
        "<tr>"
        + "".join(f'<td class="{"l" if i < left else ""}">{c}</td>' for i, c in enumerate(r))
        + "</tr>"
        for r in rows
    )
    return f"<table><tr>{th}</tr>{body}</table>"


def _yes(b) -> str:
    if b is None:
        return "-"
    return '<span class="ok">yes</span>' if b else '<span class="no">no</span>'


def _fmt(x, spec=".3f") -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, spec)


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def trial_executions(records: dict, trial: int, iterations: int) -> dict:
    """`{"init": rec, "policies": {it: rec}, "candidates": {it: [rec]}}` of one trial."""
    out = {"init": records.get(f"t{trial:03d}/init"), "policies": {}, "candidates": {}}
    for it in range(1, iterations + 1):
        out["policies"][it] = records.get(f"t{trial:03d}/i{it}/policy")
        cands, j = [], 0
        while f"t{trial:03d}/i{it}/e{j:03d}" in records:
            cands.append(records[f"t{trial:03d}/i{it}/e{j:03d}"])
            j += 1
        out["candidates"][it] = cands
    return out


def elite_stats(cands: list[dict], elites: int, num_directions: int) -> dict | None:
    """Elite statistics of one iteration's executed candidates (None if none was executed):
    counts, elite rewards and successes, and the refit distribution by `TSCEM.tell`."""
    import jax.numpy as jnp

    from cia_jax.adapt.tscem import TSCEM

    if not cands:
        return None
    rew = np.array([-np.inf if c["reward"] is None else c["reward"] for c in cands], np.float32)
    k = np.array([c["k"] for c in cands], np.int32)
    beta = np.array([c["beta"] for c in cands], np.float32)
    ne = min(elites, len(cands))
    elite = np.argsort(-rew, kind="stable")[:ne]
    cem = TSCEM(num_directions=num_directions, population=len(cands), elites=ne)
    st = cem.tell(
        cem.init(jnp.zeros((num_directions, 8)), jnp.zeros(8)),
        jnp.asarray(k),
        jnp.asarray(beta),
        jnp.asarray(rew),
    )
    fin = rew[np.isfinite(rew)]
    return {
        "executed": len(cands),
        "succeeded": int(sum(bool(c["success"]) for c in cands)),
        "reward_mean": float(fin.mean()) if fin.size else None,
        "elite_reward_mean": float(rew[elite].mean()),
        "elite_reward_max": float(rew[elite].max()),
        "elite_succeeded": int(sum(bool(cands[i]["success"]) for i in elite)),
        "elite_k": [int(k[i]) for i in elite],
        "mu_k": float(st.mu_k),
        "sigma_k": float(st.sigma_k),
        "mu_beta": float(st.mu_beta),
        "sigma_beta": float(st.sigma_beta),
    }


def reward_plot(per_trial: list[dict], iterations: int) -> str:
    """Data URI of a PNG: the reward of every execution of every trial, green if it succeeded,
    red if not; circles are candidates, squares `G(v_init)`, diamonds the policies."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6.0, 0.5 * len(per_trial) + 2), 3.6))
    col = lambda s: "#17803d" if s else "#c62828"
    for ex in per_trial:
        t = ex["trial"]
        for it in range(1, iterations + 1):
            for c in ex["candidates"][it]:
                if c["reward"] is not None:
                    x = t + (it - 1.5) * 0.3
                    ax.scatter(x, c["reward"], s=14, c=col(c["success"]), alpha=0.55, lw=0)
        recs = [(0, ex["init"], "s")] + [
            (it, ex["policies"][it], "D") for it in range(1, iterations + 1)
        ]
        for it, r, m in recs:
            if r is not None and r["reward"] is not None:
                ax.scatter(
                    t + (it - 1) * 0.15,
                    r["reward"],
                    s=46,
                    marker=m,
                    c=col(r["success"]),
                    edgecolors="k",
                    lw=0.8,
                )
    ax.set(
        xlabel="trial",
        ylabel="reward (negative alignment distance)",
        title="green: succeeded, red: failed; square: G(v_init), diamond: policy, dot: candidate",
    )
    ax.title.set_fontsize(9)
    ax.set_xticks([ex["trial"] for ex in per_trial])
    ax.grid(alpha=0.3)
    fig.tight_layout()
    uri = _png(fig)
    plt.close(fig)
    return uri


def curves_plot(workdir: Path) -> str | None:
    """Data URI of the training curves (IAAformer loss terms, TrajGAN losses and MMD) from the
    scalars `experiments.curves` wrote, or None when the run has none."""
    from experiments import curves

    series = curves.read_series(workdir)
    if not series:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [
        ("IAAformer", "iaaformer/"),
        ("TrajGAN", "trajgan/loss"),
        ("TrajGAN MMD", "trajgan/mmd"),
    ]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.2))
    for ax, (title, prefix) in zip(axes, groups, strict=True):
        for tag, pts in sorted(series.items()):
            if tag.startswith(prefix) and pts:
                s, v = zip(*pts, strict=True)
                ax.plot(s, v, label=tag.split("/", 1)[1], lw=1.2)
        ax.set(title=title, xlabel="step")
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=7)
    fig.tight_layout()
    uri = _png(fig)
    plt.close(fig)
    return uri


def render_report(
    results: dict, config: dict, records: dict, videos: dict, curves_uri: str | None
) -> str:
    """The report page as a string (pure: everything it shows is passed in)."""
    task, iters = results["task"], int(config["adapt"]["iterations"])
    rows = results.get("per_trial", [])
    per_trial = [
        {"trial": r["trial"], **trial_executions(records, r["trial"], iters)} for r in rows
    ]
    h = [f"<h1>cia-jax run: {_esc(task)}</h1>"]
    state = "complete" if results.get("complete", True) else "in progress (partial results)"
    h.append(
        f'<p class="muted">{results["trials"]} trials, {state}; hardware {_esc(results.get("hardware"))}, '
        f"candidates rolled out on {_esc(results.get('rollouts'))}. Wall time: "
        + ", ".join(f"{_esc(k)} {v:.1f} s" for k, v in results.get("wall_time_s", {}).items())
        + "</p>"
    )
    if "video_s" in results.get("wall_time_s", {}) and results["wall_time_s"].get("total_s"):
        w = results["wall_time_s"]
        h.append(
            f'<p class="muted">Rendering the videos took {100 * w["video_s"] / w["total_s"]:.1f} % '
            "of the run.</p>"
        )
    h.append("<h2>Success</h2>")
    h.append(
        _table(
            ["row", task],
            [[LABELS.get(k, k), f"{v:.2f}"] for k, v in results["success_rate"].items()],
        )
    )
    names = list(results["success_rate"])
    trows = []
    for r in rows:
        cells = [
            str(r["trial"]),
            _fmt(r.get("confidence")),
            _fmt(r.get("inversion_error_m"), ".4f"),
        ]
        cells += [_yes(r.get(k)) for k in names] + [
            str(r.get(f"executed_{i}", "-")) for i in range(1, iters + 1)
        ]
        cells.append("rejected by inversion" if r.get("rejected") else "")
        trows.append(cells)
    head = [
        "trial",
        "confidence",
        "inversion error (m)",
        *[LABELS.get(k, k) for k in names],
        *[f"executed, iter {i}" for i in range(1, iters + 1)],
        "note",
    ]
    h.append(_table(head, trows))
    h.append("<h2>Reward vs success, per trial</h2>")
    h.append(
        f'<figure><img alt="reward vs success per trial" src="{reward_plot(per_trial, iters)}">'
        "<figcaption>Every execution on the robot adapter, by trial; the reward is what "
        "TS-CEM ranks by.</figcaption></figure>"
    )
    h.append("<h2>TS-CEM elites per iteration</h2>")
    ne, nd = int(config["adapt"]["elites"]), int(config["gan"]["directions"])
    srows, agg = [], {}
    for ex in per_trial:
        for it in range(1, iters + 1):
            s = elite_stats(ex["candidates"][it], ne, nd)
            if s is None:
                continue
            agg.setdefault(it, []).append(s)
            srows.append(
                [
                    str(ex["trial"]),
                    str(it),
                    str(s["executed"]),
                    str(s["succeeded"]),
                    _fmt(s["reward_mean"]),
                    _fmt(s["elite_reward_mean"]),
                    _fmt(s["elite_reward_max"]),
                    str(s["elite_succeeded"]),
                    " ".join(map(str, s["elite_k"])),
                    _fmt(s["mu_k"], ".2f"),
                    _fmt(s["sigma_k"], ".2f"),
                    _fmt(s["mu_beta"], "+.2f"),
                    _fmt(s["sigma_beta"], ".2f"),
                ]
            )
    arows = []
    for it, ss in sorted(agg.items()):
        m = lambda k, ss=ss: float(np.mean([s[k] for s in ss if s[k] is not None]))
        arows.append(
            [
                str(it),
                str(len(ss)),
                _fmt(m("executed"), ".1f"),
                f"{sum(s['succeeded'] for s in ss)}/{sum(s['executed'] for s in ss)}",
                _fmt(m("elite_reward_mean")),
                f"{sum(s['elite_succeeded'] for s in ss)}",
                _fmt(m("sigma_k"), ".2f"),
                _fmt(m("sigma_beta"), ".2f"),
            ]
        )
    h.append(
        '<p class="muted">Per iteration, over trials (elites: the best-rewarded executed '
        f"candidates, {ne} a trial; refit: <code>TSCEM.tell</code> on them):</p>"
    )
    h.append(
        _table(
            [
                "iteration",
                "trials",
                "executed (mean)",
                "candidates succeeded",
                "elite reward (mean)",
                "elites succeeded",
                "refit sigma_k (mean)",
                "refit sigma_beta (mean)",
            ],
            arows,
        )
    )
    h.append(
        "<details><summary>per trial</summary>"
        + _table(
            [
                "trial",
                "iter",
                "executed",
                "succeeded",
                "reward mean",
                "elite reward mean",
                "elite reward max",
                "elites succeeded",
                "elite k",
                "mu_k",
                "sigma_k",
                "mu_beta",
                "sigma_beta",
            ],
            srows,
            left=0,
        )
        + "</details>"
    )
    h.append("<h2>Execution videos</h2>")
    vids = videos.get("videos", [])
    if vids:
        h.append(
            '<p class="muted">Left: the policy replayed in MuJoCo C on the trial\'s scene, from the camera '
            "that records the robot's priors (tool point and object box of the logged priors drawn on). "
            "Right: the reward's closest human demonstration at the frame nearest in IAAformer "
            "embedding space.</p>"
        )
        cells = []
        for v in vids:
            cap = (
                f"trial {v['trial']}, {'no iteration' if v['iteration'] == 0 else 'iteration ' + str(v['iteration'])}"
                f": reward {_fmt(v['reward'])}, success {'yes' if v['success'] else 'no'}; "
                f"{v['frames']} frames, {v['width']}x{v['height']}"
            )
            src = "videos/" + v["file"]
            poster = f' poster="videos/{_esc(v["poster"])}"' if v.get("poster") else ""
            cells.append(
                f'<figure><video controls muted preload="metadata"{poster} width="{v["width"]}" '
                f'height="{v["height"]}"><source src="{_esc(src)}" type="video/mp4"></video>'
                f"<figcaption>{_esc(cap)}</figcaption></figure>"
            )
        h.append('<div class="grid">' + "".join(cells) + "</div>")
    else:
        h.append(
            '<p class="muted">No videos in this run (<code>--no-video</code>, or not on the simulated robot).</p>'
        )
    refused = [
        (ex["trial"], it, r["rejected"])
        for ex in per_trial
        for it, r in [(0, ex["init"]), *ex["policies"].items()]
        if r is not None and r.get("rejected")
    ]
    if refused:
        h.append(
            '<p class="muted">Policies refused by the safety checks (never executed, no video):</p>'
        )
        h.append(
            _table(
                ["trial", "iteration", "reason"], [[str(t), str(i), _esc(r)] for t, i, r in refused]
            )
        )
    h.append("<h2>Training curves</h2>")
    if curves_uri:
        h.append(f'<figure><img alt="training curves" src="{curves_uri}"></figure>')
    h.append(
        '<p class="muted">TensorBoard event files: <code>tensorboard --logdir tensorboard</code> in the '
        "workdir.</p>"
    )
    h.append("<h2>Config</h2>")
    from experiments.workdir import flatten

    fields = flatten(config).items()
    h.append(_table(["field", "value"], [[_esc(k), _esc(v)] for k, v in fields]))
    body = "\n".join(h)
    return (
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>cia-jax {_esc(task)}</title>'
        f"<style>{CSS}</style></head><body>\n{body}\n</body></html>\n"
    )


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(
            f"{path}: not found (is this a workdir of experiments.run?)"
        ) from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from None


def write_report(workdir: str | os.PathLike, say=print) -> Path:
    """Writes `workdir/report.html` (atomically) from the files of the run; returns its path."""
    from cia_jax.adapt.log import ExecutionLog

    workdir = Path(workdir)
    results = _read_json(workdir / "results.json")
    config = results.get("config") or _read_json(workdir / "config.json")
    log_path = workdir / "executions.jsonl"
    records = ExecutionLog(log_path).records if log_path.exists() else {}
    vpath = workdir / "videos" / "index.json"
    videos = _read_json(vpath) if vpath.exists() else {}
    videos = {
        "videos": [v for v in videos.get("videos", []) if (workdir / "videos" / v["file"]).exists()]
    }
    for v in videos["videos"]:
        if v.get("poster") and not (workdir / "videos" / v["poster"]).exists():
            v.pop("poster")
    page = render_report(results, config, records, videos, curves_plot(workdir))
    out = workdir / "report.html"
    tmp = workdir / ".report.html.tmp"
    tmp.write_text(page)
    os.replace(tmp, out)
    say(f"[report] {out}")
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m experiments.report WORKDIR", file=sys.stderr)
        return 2
    try:
        write_report(argv[0])
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
