"""Markdown tables and PNG figures generated from a results.json, never typed by hand."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

GREEN, ORANGE = "#2ca02c", "#ff7f0e"
MODEL_LABELS = {"teacher": "Teacher", "orbit_mean": "Orbit-mean student", "lambda_0": "λ=0 (pooled)"}


def label(model: str) -> str:
    return MODEL_LABELS.get(model, model.replace("lambda_", "λ="))


def fmt(entry: dict | None, digits: int = 3) -> str:
    """`mean ± std` of an aggregated metric, or an em dash."""
    if not entry:
        return "—"
    return f"{entry['mean']:.{digits}f} ± {entry['std']:.{digits}f}"


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def gap_table(models: dict) -> str:
    name = "teacher" if "teacher" in models else next(iter(models))
    t = models[name]
    return table(
        ["model", "rank canon", "rank held-out", "collapse", "cos mean", "cos worst"],
        [
            [
                label(name),
                fmt(t["rank_canon"], 1),
                fmt(t["rank_heldout"], 1),
                fmt(t["collapse"], 2) + "×",
                fmt(t["cos_mean"]),
                fmt(t["cos_worst"]),
            ]
        ],
    )


def repair_table(models: dict) -> str:
    rows = [
        [
            label(m),
            fmt(r["rank_canon"], 1),
            fmt(r["rank_heldout"], 1),
            fmt(r["r10_canon"]),
            fmt(r["r10_heldout"]),
            fmt(r["cos_mean"]),
            fmt(r["cos_worst"]),
            fmt(r["select_canon"]),
            fmt(r["select_heldout"]),
        ]
        for m, r in models.items()
    ]
    return table(
        [
            "model",
            "rank canon",
            "rank held-out",
            "R@10 canon",
            "R@10 held-out",
            "cos mean",
            "cos worst",
            "select canon",
            "select held-out",
        ],
        rows,
    )


def rollout_table(models: dict) -> str:
    rows = []
    for m, r in models.items():
        if "rollout" not in r:
            continue
        mean, worst = r["rollout"]["mean"]["mean"], r["rollout"]["worst"]["mean"]
        rows.append([label(m)] + [f"{x:.3f}" for x in mean] + [f"{x:.3f}" for x in worst])
    if not rows:
        return "_no rollout chains (episodes too short)_"
    hops = (len(rows[0]) - 1) // 2
    return table(
        ["model"] + [f"mean hop {h + 1}" for h in range(hops)] + [f"worst hop {h + 1}" for h in range(hops)],
        rows,
    )


def certificate_table(cert: dict) -> str:
    rows = [
        [
            c["axis"],
            f"{c['r2_joint']:.4f}",
            f"{c['r2_action_only']:.4f}",
            " / ".join(f"{v:.4f}" for k, v in c.items() if k.startswith("task_r2_") and k != "task_r2_gap"),
            f"{c['task_r2_gap']:.4f}",
            f"**{c['verdict']}**",
        ]
        for c in cert.values()
    ]
    return table(
        ["axis", "R² joint (view+state)", "R² action only", "task R² per view", "parity gap", "verdict"], rows
    )


def make_break_table(mb: dict) -> str:
    rows = [
        [
            label(m),
            f"{v['delta_metric_mean']:.2f}",
            "[{:.2f}, {:.2f}]".format(*v["delta_metric_ci"]),
            f"{v['delta_dispersion_mean']:.4f}",
            "[{:.4f}, {:.4f}]".format(*v["delta_dispersion_ci"]),
            f"{v['epsilon']:.1f}",
            f"**{v['verdict']}**",
        ]
        for m, v in mb.items()
    ]
    return table(
        ["model vs teacher", "Δ metric (−rank)", "95% CI", "Δ dispersion (1−cos)", "95% CI", "ε", "verdict"],
        rows,
    )


def tdmpc_audit_table(models: dict, reference: str | None = None) -> str:
    """TD-MPC audits {model: metrics}, each metric a per-hop list (or {"mean": list} over seeds).

    `reference`: a model of `models` whose abs consistency the others' is also given against.
    """
    reference = reference if reference in models else None

    def value(entry):
        return entry["mean"] if isinstance(entry, dict) else entry

    def hops(entry, digits: int = 3) -> str:
        v = value(entry)
        return f"{v[0]:.{digits}f} / {v[-1]:.{digits}f}"

    def scalar(entry) -> str:
        return f"{value(entry):.5f}"

    def against(m) -> str:
        if reference is None:
            return scalar(m["consistency_abs"])
        ratio = value(m["consistency_abs"]) / value(models[reference]["consistency_abs"])
        return f"{scalar(m['consistency_abs'])} ({ratio:.2f}x)"

    def small(entry) -> str:  # the action effect spans orders of magnitude between models
        if entry is None:
            return "-"
        v = value(entry)
        return f"{v[0]:.2g} / {v[-1]:.2g}"

    return table(
        [
            "model",
            "agree mean (hop 1 / H)",
            "agree worst",
            "rank abs",
            "rank rel",
            "consistency abs" if reference is None else f"consistency abs (x {reference})",
            "consistency rel",
            "action effect",
            "disagreement / effect",
            "effect calibration",
            "counterfactual error",
        ],
        [
            [
                name,
                hops(m["agreement_mean"]),
                hops(m["agreement_worst"]),
                hops(m["rank_abs"], 2),
                hops(m["rank_rel"], 2),
                against(m),
                scalar(m["consistency_rel"]),
                small(m.get("action_effect")),
                small(m.get("disagreement_fraction")),
                small(m.get("effect_calibration")),
                small(m.get("counterfactual_error")),
            ]
            for name, m in models.items()
        ],
    )


def tdmpc_value_table(heads: dict) -> str:
    """TD-MPC's reward and value heads against the data, {model: value_metrics}."""
    return table(
        [
            "model",
            "frames",
            "reward mae (corr)",
            "return mean",
            "V mean",
            "V mae (corr)",
            "min Q mae (corr)",
            "V rank corr in episode",
        ],
        [
            [
                name,
                str(h["frames"]),
                f"{h['reward_mae']:.3f} ({h['reward_corr']:.2f})",
                f"{h['return_mean']:.2f}",
                f"{h['v_mean']:.2f}",
                f"{h['v_mae']:.2f} ({h['v_corr']:.2f})",
                f"{h['q_mae']:.2f} ({h['q_corr']:.2f})",
                f"{h['v_rank_corr']:.2f}",
            ]
            for name, h in heads.items()
        ],
    )


def tdmpc_scene_table(scenes: dict) -> str:
    """What TD-MPC's rollouts know of the scene, {model: scene_probe}: per hop the read-out's
    agent and block keypoint errors (px), and in brackets those of predicting no motion; first, a
    read-out's errors on the encoded frames (what the encoder carries)."""
    any_scene = next(iter(scenes.values()))
    horizon = len(any_scene["agent_px"])
    hops = sorted({h for h in (1, 5, 10, horizon) if h <= horizon})
    header = ["model", "encoded: agent / block px"]
    header += [f"hop {h}: agent px (still)" for h in hops] + [f"hop {h}: block px (still)" for h in hops]
    rows = []
    for name, m in scenes.items():
        agent = [f"{m['agent_px'][h - 1]:.1f} ({m['still_agent_px'][h - 1]:.1f})" for h in hops]
        block = [f"{m['block_px'][h - 1]:.1f} ({m['still_block_px'][h - 1]:.1f})" for h in hops]
        rows.append([name, f"{m['encoded_agent_px']:.1f} / {m['encoded_block_px']:.1f}", *agent, *block])
    return table(header, rows)


def n_sweep_table(sweep: dict) -> str:
    rows = [
        [n, fmt(r["rank_canon"], 1), fmt(r["rank_heldout"], 1), fmt(r["collapse"], 2), fmt(r["cos_mean"])]
        for n, r in sweep["teacher"].items()
    ]
    return table(["n", "teacher rank canon", "rank held-out", "collapse", "cos mean"], rows)


def lambda_cost(sweep: dict) -> dict[str, dict[str, float]]:
    """Mean rank over views relative to lambda 0, per n and lambda (negative is better)."""
    out: dict[str, dict[str, float]] = {}
    for key, r in sweep["lambda"].items():
        n, lam = key.split(":")
        out.setdefault(n, {})[lam] = (r["rank_canon"]["mean"] + r["rank_heldout"]["mean"]) / 2
    return {n: {lam: v - vals["0"] for lam, v in vals.items()} for n, vals in out.items() if "0" in vals}


def lambda_table(sweep: dict) -> str:
    cost = lambda_cost(sweep)
    lams = sorted({lam for v in cost.values() for lam in v}, key=float)
    return table(
        ["n"] + [f"Δrank λ={lam}" for lam in lams],
        [[n] + [f"{v.get(lam, float('nan')):+.2f}" for lam in lams] for n, v in cost.items()],
    )


def axes_table(axes: dict) -> str:
    rows = [
        [
            k,
            fmt(r["rank_canon"], 1),
            fmt(r["rank_heldout"], 1),
            fmt(r["collapse"], 2),
            fmt(r["cos_mean"]),
            fmt(r["cos_worst"]),
        ]
        for k, r in axes.items()
    ]
    return table(
        ["teacher variant", "rank canon", "rank held-out", "collapse", "cos mean", "cos worst"], rows
    )


def markdown_report(results: dict) -> str:
    """The full report: provenance, then one section per table present in results."""
    meta = results["provenance"]
    parts = [
        "# lerobot-orbit audit report",
        "",
        f"- dataset: `{meta['dataset']}` ({meta['frames']} frames, {meta['episodes']} episodes)",
        f"- encoder: **{meta['encoder']}** — {meta['encoder_note']}",
        f"- device: {results['device']}; seeds: {results['seeds']}; n_train {meta['n_train']}, "
        f"pool {meta['n_test']}, {meta['steps']} steps; values are mean ± std over seeds",
        "",
        "## Admissibility certificate",
        certificate_table(results["certificate"]),
        "",
        "## Orbit dispersion of the "
        + ("teacher" if "teacher" in results["models"] else "audited model")
        + " (paper Table 2)",
        gap_table(results["models"]),
        "",
        "## Repair (paper Table 3)",
        repair_table(results["models"]),
        "",
        "## Latent rollout, cross-view cosine per hop (paper Tables 4-5)",
        rollout_table(results["models"]),
        "",
    ]
    if results.get("make_break"):
        parts += ["## Make/break (Definition 1)", make_break_table(results["make_break"]), ""]
    sweeps = results.get("sweeps", {})
    if "n" in sweeps:
        parts += [
            "## n sweep (teacher)",
            n_sweep_table(sweeps["n"]),
            "",
            "## Cost of orbit-constancy vs λ (mean rank relative to λ=0)",
            lambda_table(sweeps["n"]),
            "",
        ]
    if "axes" in sweeps:
        parts += ["## Optimisation and capacity axes (teacher)", axes_table(sweeps["axes"]), ""]
    figures = results.get("figures", [])
    if figures:
        parts += ["## Figures"] + [f"![{Path(f).stem}]({f})" for f in figures]
    return "\n".join(parts) + "\n"


# Figures ------------------------------------------------------------------------------------
def bar_with_err(ax, xs, means, stds, width, offset, color, name):
    ax.bar(np.arange(len(xs)) + offset, means, width, yerr=stds, color=color, label=name, capsize=3)


def grouped_bars(ax, models: dict, specs: tuple) -> None:
    """Two bars per model, one per (metric key, offset, colour, legend name) in `specs`."""
    names = list(models)
    for key, off, color, nm in specs:
        bar_with_err(
            ax,
            names,
            [models[m][key]["mean"] for m in names],
            [models[m][key]["std"] for m in names],
            0.4,
            off,
            color,
            nm,
        )


def figure_main(models: dict, path: Path) -> Path:
    """Left: rank per view; right: agreement mean and worst, per model."""
    names = list(models)
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    grouped_bars(
        a,
        models,
        (
            ("rank_canon", -0.2, "#1f77b4", "abs (canonical)"),
            ("rank_heldout", 0.2, "#d62728", "rel (held out)"),
        ),
    )
    a.set_ylabel("retrieval mean rank (lower is better)")
    grouped_bars(b, models, (("cos_mean", -0.2, GREEN, "mean"), ("cos_worst", 0.2, ORANGE, "worst")))
    b.axhline(0, color="k", lw=0.6)
    b.set_ylabel("cross-view cosine")
    for ax in (a, b):
        ax.set_xticks(range(len(names)), [label(m) for m in names], rotation=25, ha="right")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def figure_n_sweep(sweep: dict, path: Path) -> Path:
    ns = [int(n) for n in sweep["teacher"]]
    t = sweep["teacher"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for key, color, nm in (
        ("rank_canon", "#1f77b4", "abs (trained)"),
        ("rank_heldout", "#d62728", "rel (held out)"),
    ):
        a.errorbar(
            ns,
            [t[str(n)][key]["mean"] for n in ns],
            [t[str(n)][key]["std"] for n in ns],
            marker="o",
            color=color,
            label=nm,
            capsize=3,
        )
    a.set(xscale="log", xlabel="n_train", ylabel="teacher mean rank", title="a. rank per view")
    a.legend()
    b.errorbar(
        ns,
        [t[str(n)]["collapse"]["mean"] for n in ns],
        [t[str(n)]["collapse"]["std"] for n in ns],
        marker="o",
        color="k",
        capsize=3,
    )
    b.set(xscale="log", xlabel="n_train", ylabel="collapse (held-out / canonical rank)", title="b. collapse")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def figure_lambda(sweep: dict, path: Path) -> Path:
    cost = lambda_cost(sweep)
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for n, vals in cost.items():
        lams = sorted(vals, key=float)
        ax.plot([max(float(x), 0.5) for x in lams], [vals[x] for x in lams], marker="o", label=f"n={n}")
    ax.axhline(0, color="k", lw=0.6)
    ax.set(
        xscale="log",
        xlabel="λ (0 drawn at 0.5)",
        ylabel="Δ mean rank vs λ=0 (negative is better)",
        title="cost of orbit-constancy",
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def figure_rollout(models: dict, path: Path) -> Path:
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8), sharex=True)
    for m, r in models.items():
        if "rollout" not in r:
            continue
        hops = np.arange(1, len(r["rollout"]["mean"]["mean"]) + 1)
        for ax, key in ((a, "mean"), (b, "worst")):
            ax.errorbar(
                hops,
                r["rollout"][key]["mean"],
                r["rollout"][key]["std"],
                marker="o",
                label=label(m),
                capsize=3,
            )
    a.set(xlabel="hop (Δ each)", ylabel="cross-view cosine", title="mean")
    b.set(xlabel="hop (Δ each)", title="worst")
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def figure_montage(rows: list[dict], path: Path) -> Path:
    """Rows of [obs t, true t+Δ, retrieved with abs, retrieved with rel]; green correct, orange wrong."""
    fig, axes = plt.subplots(len(rows), 4, figsize=(8, 2.2 * len(rows)), squeeze=False)
    titles = ["observation t", "true t+Δ", "retrieved (abs)", "retrieved (rel)"]
    for i, row in enumerate(rows):
        for j, key in enumerate(("obs", "true", "abs", "rel")):
            ax = axes[i, j]
            ax.imshow(row[key])
            ax.set_xticks([])
            ax.set_yticks([])
            if key in ("abs", "rel"):
                color = GREEN if row[f"{key}_correct"] else ORANGE
                for s in ax.spines.values():
                    s.set_edgecolor(color)
                    s.set_linewidth(4)
            if i == 0:
                ax.set_title(titles[j], fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
