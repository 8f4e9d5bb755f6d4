"""Which notations does a model break on? Certify every registered re-writing, then measure.

1. `certify_notations`: the admissibility certificate (parity, joint vs action-only
   reconstructibility) of every registered notation against `abs`, on data. A notation is
   *certified* when the verdict is `bijective`; a lossy one must come out rejected.
2. `measure_notations`: a trained predictor on every certified notation it may never have seen,
   each standardised with its own train-split statistics (as LeRobot's normaliser would fit
   whatever a dataset stores): retrieval rank and its collapse factor against `abs`, agreement
   of its predictions with the `abs` predictions (mean and worst), 32-candidate selection.
3. `run_transfer`: the abs teacher, a model repaired on {abs, rel}, and one repaired on every
   certified notation but a held-out one, each measured on every certified notation (the
   held-out one tells whether agreement transfers to a notation no model trained on).
"""

from collections.abc import Callable, Sequence

import numpy as np
import torch

from lerobot_orbit.audit.certificate import certify
from lerobot_orbit.audit.experiments import aggregate
from lerobot_orbit.audit.metrics import (
    action_selection,
    candidate_indices,
    cosine,
    recall_at_k,
    retrieval_ranks,
)
from lerobot_orbit.audit.protocol import Pairs, TrainSettings, sample_split, train_predictor
from lerobot_orbit.core.loss import PAPER_LAMBDA
from lerobot_orbit.core.views import NOTATIONS, to_view
from lerobot_orbit.models.predictor import OrbitPredictor, window_statistics

CANONICAL = "abs"


def candidate_notations(names: Sequence[str] | None = None) -> list[str]:
    """The notations to examine: every registered one but `abs` unless `names` are given."""
    names = [n for n in NOTATIONS if n != CANONICAL] if names is None else list(names)
    unknown = [n for n in names if n not in NOTATIONS]
    if unknown:
        raise ValueError(f"unknown notation(s) {unknown}; registered: {list(NOTATIONS)}.")
    return names


def certify_notations(
    pairs: Pairs, names: Sequence[str], seed: int, n_train: int, n_test: int
) -> dict[str, dict]:
    """Certificate of each notation against abs, with `certified` (verdict bijective)."""
    tr, te = sample_split(pairs, seed, n_train, n_test, clip=True)
    p = pairs

    def split(x):
        return x[tr], x[te]

    z, y, s, a = split(p.z), split(p.z_next), split(p.state), split(p.windows)
    out = {}
    for name in names:
        cert = certify(z, y, s, (CANONICAL, a), (name, split(to_view(p.windows, p.state, name))))
        out[name] = {
            **cert,
            "declared_lossy": NOTATIONS[name].lossy,
            "certified": cert["verdict"] == "bijective",
            "doc": NOTATIONS[name].doc,
        }
    return out


@torch.no_grad()
def measure_notations(
    model: OrbitPredictor, train: Pairs, test: Pairs, names: Sequence[str], seed: int, n_candidates: int = 32
) -> dict[str, dict]:
    """The model on each notation (abs included, as the reference), see the module docstring.

    Notations the model was not built with are added with their train-split statistics.
    """
    for name in names:
        if name not in model.views:
            model.add_view(name, *window_statistics(to_view(train.windows, train.state, name)))
    z, y = model.embed(test.z), model.embed(test.z_next)
    views = list(dict.fromkeys([CANONICAL, *names]))
    preds = {v: model(z, to_view(test.windows, test.state, v), v) for v in views}
    cands = candidate_indices(len(test), n_candidates, torch.Generator().manual_seed(seed + 30_000))
    rank_abs = float(retrieval_ranks(preds[CANONICAL], y).float().mean())
    out = {}
    for v in views:
        ranks = retrieval_ranks(preds[v], y)
        cos = cosine(preds[v], preds[CANONICAL])
        out[v] = {
            "rank": float(ranks.float().mean()),
            "r10": recall_at_k(ranks),
            "collapse": float(ranks.float().mean()) / rank_abs,
            "cos_mean": float(cos.mean()),
            "cos_worst": float(cos.min()),
            "select": action_selection(model, z, y, test.windows, test.state, v, cands),
        }
    return out


def run_transfer(
    pairs: Pairs,
    certified: Sequence[str],
    heldout: str,
    seeds: Sequence[int],
    n_train: int,
    n_test: int,
    settings: TrainSettings,
    lambda_: float = PAPER_LAMBDA,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Teacher vs repaired on {abs, rel} vs repaired on every certified notation but `heldout`.

    Returns {"models": {name: {"views": [...], "axes": {notation: aggregated metrics}}}}.
    """
    if heldout not in certified:
        raise ValueError(f"--heldout={heldout!r} must be a certified notation; certified: {list(certified)}.")
    training = [CANONICAL, *[v for v in certified if v not in (CANONICAL, heldout)]]
    if "rel" not in training:
        raise ValueError("the transfer experiment needs rel certified and not held out.")
    # (mode, lambda, views the model knows); the teacher knows rel's statistics, trains on abs.
    specs = {
        "teacher": ("teacher", 0.0, [CANONICAL, "rel"]),
        "repaired_abs_rel": ("repaired", lambda_, [CANONICAL, "rel"]),
        f"repaired_{len(training)}_views": ("repaired", lambda_, training),
    }
    per_seed: dict[str, dict[str, list]] = {m: {} for m in specs}
    for seed in seeds:
        tr, te = sample_split(pairs, seed, n_train, n_test, clip=True)
        train, test = pairs.take(tr), pairs.take(te)
        for name, (mode, lam, views) in specs.items():
            model = train_predictor(train, mode, lam, settings, seed, views=views)
            for axis, metrics in measure_notations(model, train, test, certified, seed).items():
                per_seed[name].setdefault(axis, []).append(metrics)
            if progress:
                progress(f"transfer seed {seed} {name}")
    return {
        "heldout": heldout,
        "lambda": lambda_,
        "seeds": list(seeds),
        "models": {
            name: {
                "trained_views": [CANONICAL] if specs[name][0] == "teacher" else specs[name][2],
                "axes": {a: aggregate(v) for a, v in axes.items()},
            }
            for name, axes in per_seed.items()
        },
    }


def ranked(measured: dict[str, dict], key: str = "collapse") -> list[tuple[str, float]]:
    """Notations by how badly the model breaks on them (largest collapse first), abs left out."""
    rows = [(v, m[key] if not isinstance(m[key], dict) else m[key]["mean"]) for v, m in measured.items()]
    return sorted([r for r in rows if r[0] != CANONICAL], key=lambda r: -r[1])


def axes_figure(results: dict, path) -> None:
    """Collapse factor per certified notation (log scale), one bar group per model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = {}
    if "model" in results:
        series["checkpoint"] = {v: m["collapse"] for v, m in results["model"].items()}
    for name, model in results.get("transfer", {}).get("models", {}).items():
        series[name] = {v: m["collapse"]["mean"] for v, m in model["axes"].items()}
    axes = [v for v in results["certified"] if v != CANONICAL]
    fig, ax = plt.subplots(figsize=(1.2 + 1.1 * len(axes), 3.6))
    width = 0.8 / max(len(series), 1)
    x = np.arange(len(axes))
    for k, (name, values) in enumerate(series.items()):
        ax.bar(x + k * width, [values.get(v, np.nan) for v in axes], width, label=name)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_yscale("log")
    ax.set_xticks(x + width * (len(series) - 1) / 2, axes, rotation=30, ha="right")
    ax.set_ylabel("retrieval rank / rank in abs")
    heldout = results.get("transfer", {}).get("heldout")
    ax.set_title(
        "collapse per certified notation" + (f" (held out of training: {heldout})" if heldout else "")
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="png")
    plt.close(fig)
