"""The paper's experiments as one grid on cached latents (`lerobot-orbit-ablate`).

`ProtocolData` holds the cut pairs once; `run_headline` trains the headline models per seed and
evaluates them; the sweeps reuse the same pairs, so latents are identical across conditions
(the n sweep slices one fixed training set, as in the paper's section 5.2).
"""

import logging
import re
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from lerobot_orbit.audit.certificate import certify, summarise_window
from lerobot_orbit.audit.metrics import make_break
from lerobot_orbit.audit.protocol import (
    LONG_STEPS,
    Chains,
    Pairs,
    TrainSettings,
    build_pairs,
    evaluate,
    make_chains,
    per_sample,
    sample_split,
    split_episodes,
    train_predictor,
)
from lerobot_orbit.core.io import replace_dir
from lerobot_orbit.core.views import to_view
from lerobot_orbit.datasets.reading import read_columns
from lerobot_orbit.datasets.splits import write_training_split
from lerobot_orbit.latents.cache import LatentCache
from lerobot_orbit.latents.encoders import EncoderConfig
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitConfig, OrbitWMConfig
from lerobot_orbit.policies.orbit_wm.processor_orbit_wm import make_orbit_wm_pre_post_processors

log = logging.getLogger(__name__)
HEADLINE_MODELS = ("teacher", "orbit_mean", "lambda_0", "lambda_1", "lambda_4", "lambda_16")
Progress = Callable[[str], None]


def parse_model(name: str) -> tuple[str, float]:
    """Model name -> (mode, lambda): teacher, orbit_mean, lambda_<x> (lambda_0 is pooled)."""
    if name in ("teacher", "orbit_mean"):
        return name, 0.0
    m = re.fullmatch(r"lambda_(\d+(?:\.\d+)?)", name)
    if not m:
        raise ValueError(f"Unknown model {name!r}; expected teacher, orbit_mean or lambda_<number>.")
    lam = float(m.group(1))
    return ("pooled" if lam == 0 else "repaired"), lam


@dataclass
class ProtocolData:
    latents: Tensor
    actions: Tensor
    states: Tensor
    episode: np.ndarray
    episode_last: np.ndarray
    pairs: Pairs
    chain_ok: np.ndarray
    horizon: int
    offsets: list[int]
    hops: int


def load_protocol_data(
    dataset,
    cache: LatentCache,
    horizon: int,
    offsets: Sequence[int],
    hops: int,
    exclude_dims: Sequence[int] = (),
) -> ProtocolData:
    """Cut pairs from a dataset's columns and its latent cache (which must cover every frame).

    The protocol writes every view against `states`. With `exclude_dims` (ALOHA's grippers) those
    action dims get an anchor of 0, so they stay absolute in `rel` and every other view, as
    `--orbit.exclude_dims` does in training.
    """
    cols = read_columns(dataset, ["action", "observation.state"])
    actions = torch.from_numpy(cols["action"]).float()
    states = torch.from_numpy(cols["observation.state"]).float()
    if exclude_dims:
        bad = [d for d in exclude_dims if not 0 <= d < min(actions.shape[1], states.shape[1])]
        if bad:
            raise ValueError(f"--exclude_dims {bad} out of range for actions of width {actions.shape[1]}.")
        states[:, list(exclude_dims)] = 0.0
    for key, x in (("action", actions), ("observation.state", states)):
        if not torch.isfinite(x).all():
            raise ValueError(f"dataset column {key} contains NaN or inf values; clean the dataset first.")
    if len(cache) != len(actions):
        raise ValueError(
            f"latent cache has {len(cache)} frames but the dataset has {len(actions)}: "
            "rebuild it with lerobot-orbit-encode."
        )
    episode, last = cache.episode_index.numpy(), cache.episode_last.numpy()
    short = int((np.bincount(episode)[np.unique(episode)] <= horizon).sum())
    if short:
        log.warning("%d episode(s) are not longer than Delta = %d frames and give no pairs.", short, horizon)
    latents = cache.latents  # the offline protocol holds all latents: small datasets only
    pairs, chain_ok = build_pairs(latents, actions, states, episode, last, horizon, offsets, hops)
    return ProtocolData(
        latents, actions, states, episode, last, pairs, chain_ok, horizon, list(offsets), hops
    )


def heldout_chains(data: ProtocolData, seed: int, n: int) -> Chains | None:
    """Up to n rollout chains that start in the test episodes of `seed`'s split."""
    _, test_eps = split_episodes(data.pairs.episode, seed)
    ok = np.flatnonzero(data.chain_ok & np.isin(data.pairs.episode, list(test_eps)))
    if len(ok) == 0:
        return None
    rng = np.random.default_rng(seed + 40_000)
    starts = data.pairs.index[rng.choice(ok, min(n, len(ok)), replace=False)]
    return make_chains(data.latents, data.actions, data.states, starts, data.horizon, data.offsets, data.hops)


def train_models(
    train: Pairs,
    models: Sequence[str],
    settings: TrainSettings,
    seed: int,
    progress: Progress | None = None,
    times: dict[str, float] | None = None,
) -> dict[str, torch.nn.Module]:
    """Train the named models for one seed; `orbit_mean` reuses this seed's teacher. With
    `times`, each model's training wall time (s) is written into it."""
    out = {}
    for name in sorted(models, key=lambda m: m != "teacher"):
        start = time.perf_counter()
        mode, lam = parse_model(name)
        teacher = None
        if mode == "orbit_mean":
            teacher = out.get("teacher") or train_predictor(train, "teacher", 0.0, settings, seed)
        out[name] = train_predictor(train, mode, lam, settings, seed, teacher)
        if times is not None:
            times[name] = round(time.perf_counter() - start, 3)
        if progress:
            progress(f"seed {seed} {name}")
    return out


def aggregate(per_seed: list[dict]) -> dict[str, dict]:
    """Mean and std over seeds of every scalar metric, per-hop lists element-wise."""
    out: dict[str, dict] = {}
    for key in per_seed[0]:
        values = [r[key] for r in per_seed]
        if isinstance(values[0], dict):  # rollout: {"mean": [...], "worst": [...]}
            out[key] = {
                k: {
                    "mean": np.mean([v[k] for v in values], 0).tolist(),
                    "std": np.std([v[k] for v in values], 0).tolist(),
                }
                for k in values[0]
            }
        else:
            out[key] = {"mean": float(np.mean(values)), "std": float(np.std(values))}
    return out


def run_headline(
    data: ProtocolData,
    models: Sequence[str],
    seeds: Sequence[int],
    n_train: int,
    n_test: int,
    settings: TrainSettings,
    progress: Progress | None = None,
) -> dict[str, dict]:
    """Headline table: every model x seed.

    Returns {"models": aggregated metrics, "make_break": Definition 1 per model, "per_seed":
    {model: [metrics per seed]}, "cell_s": {model: [training seconds per seed]}, "trained":
    {seed: {model: predictor}}, "tests": {seed: Pairs}}.
    """
    per_model: dict[str, list] = {m: [] for m in models}
    cell_s: dict[str, list] = {m: [] for m in models}
    samples: dict[str, list] = {m: [] for m in models}
    trained, tests = {}, {}
    for seed in seeds:
        tr, te = sample_split(data.pairs, seed, n_train, n_test)
        train, test = data.pairs.take(tr), data.pairs.take(te)
        chains = heldout_chains(data, seed, n_test)
        tests[seed] = test
        times: dict[str, float] = {}
        trained[seed] = train_models(train, models, settings, seed, progress, times)
        for name in models:
            cell_s[name].append(times[name])
        for name, model in trained[seed].items():
            per_model[name].append(evaluate(model, test, chains, seed))
            samples[name].append(per_sample(model, test))
    return {
        "models": {m: aggregate(v) for m, v in per_model.items()},
        "make_break": make_break_table(samples),
        "per_seed": per_model,
        "cell_s": cell_s,
        "trained": trained,
        "tests": tests,
    }


def make_break_table(samples: dict[str, list], epsilon_fraction: float = 0.02) -> dict:
    """Definition 1 for each model against the teacher, on test samples pooled over seeds.

    Task metric: negative retrieval rank averaged over the two views (higher is better);
    dispersion: 1 - cos between the two views' predictions; epsilon = 2% of the pool size.
    """
    if "teacher" not in samples:
        return {}
    ref = samples["teacher"]
    pool = len(ref[0]["rank"])
    out = {}
    for name, runs in samples.items():
        if name == "teacher":
            continue
        d_metric = np.concatenate([r0["rank"] - r["rank"] for r0, r in zip(ref, runs, strict=True)])
        d_disp = np.concatenate([r["dispersion"] - r0["dispersion"] for r0, r in zip(ref, runs, strict=True)])
        out[name] = make_break(d_metric, d_disp, epsilon=epsilon_fraction * pool)
    return out


def run_certificate(data: ProtocolData, seed: int, n_train: int, n_test: int) -> dict[str, dict]:
    """Certificates of the abs/rel axis (expected bijective) and a lossy window summary (rejected)."""
    tr, te = sample_split(data.pairs, seed, n_train, n_test, clip=True)
    p = data.pairs

    def split(x):
        return x[tr], x[te]

    z, y, s = split(p.z), split(p.z_next), split(p.state)
    abs_w, rel_w = split(p.windows), split(to_view(p.windows, p.state, "rel"))
    mean_w = split(summarise_window(p.windows, "mean"))
    return {
        "abs_rel": certify(z, y, s, ("abs", abs_w), ("rel", rel_w)),
        "window_mean": certify(z, y, s, ("concat", abs_w), ("mean", mean_w)),
    }


def run_n_sweep(
    data: ProtocolData,
    ns: Sequence[int],
    lambdas: Sequence[float],
    seeds: Sequence[int],
    n_test: int,
    settings: TrainSettings,
    progress: Progress | None = None,
) -> dict:
    """Teacher collapse/cos against n, and rank cost of each lambda relative to lambda 0 at each n.

    Training sets are prefixes of one fixed max(ns) sample, so latents are identical across n.
    """
    out = {"n": list(ns), "teacher": {}, "lambda": {}}
    for seed in seeds:
        tr, te = sample_split(data.pairs, seed, max(ns), n_test)
        test = data.pairs.take(te)
        for n in ns:
            train = data.pairs.take(tr[:n])
            res = evaluate(train_predictor(train, "teacher", 0.0, settings, seed), test, None, seed)
            out["teacher"].setdefault(str(n), []).append(res)
            for lam in lambdas:
                mode = "pooled" if lam == 0 else "repaired"
                r = evaluate(train_predictor(train, mode, lam, settings, seed), test, None, seed)
                out["lambda"].setdefault(f"{n}:{lam:g}", []).append(r)
            if progress:
                progress(f"n sweep seed {seed} n {n}")
    out["teacher"] = {k: aggregate(v) for k, v in out["teacher"].items()}
    out["lambda"] = {k: aggregate(v) for k, v in out["lambda"].items()}
    return out


def run_axes(
    data: ProtocolData,
    seeds: Sequence[int],
    n_train: int,
    n_test: int,
    settings: TrainSettings,
    long_steps: int = LONG_STEPS,
    big: tuple[int, int] = (2048, 3),
    progress: Progress | None = None,
) -> dict:
    """Optimisation (800 vs 8000 steps) and capacity (1024/2 vs 2048/3) axes for the teacher."""
    variants = {
        "base": settings,
        f"steps_{long_steps}": replace(settings, steps=long_steps),
        f"capacity_{big[0]}x{big[1]}": replace(
            settings, predictor=replace(settings.predictor, hidden_dim=big[0], depth=big[1])
        ),
    }
    out: dict[str, list] = {k: [] for k in variants}
    for seed in seeds:
        tr, te = sample_split(data.pairs, seed, n_train, n_test)
        train, test = data.pairs.take(tr), data.pairs.take(te)
        for name, s in variants.items():
            out[name].append(evaluate(train_predictor(train, "teacher", 0.0, s, seed), test, None, seed))
            if progress:
                progress(f"axes seed {seed} {name}")
    return {k: aggregate(v) for k, v in out.items()}


def export_policy(
    predictor,
    ds_meta,
    train: Pairs,
    path,
    mode: str,
    lambda_: float,
    settings: TrainSettings,
    encoder: EncoderConfig,
    exclude_dims: Sequence[int] = (),
) -> None:
    """Save a protocol predictor as an `orbit_wm` checkpoint (usable by plan-eval and lerobot-eval).

    The checkpoint is written to a temporary folder and renamed into place.
    """

    from lerobot.policies.factory import make_policy

    config = OrbitWMConfig(
        device="cpu",
        fps=ds_meta.fps,
        predictor=replace(settings.predictor),
        orbit=OrbitConfig(mode=mode, lambda_=lambda_, exclude_dims=list(exclude_dims)),
        encoder=replace(encoder),
    )
    policy = make_policy(config, ds_meta=ds_meta)  # LeRobot's feature split; statistics replaced below
    policy.predictor.load_state_dict(predictor.state_dict())
    policy.remember_windows(to_view(train.windows, train.state, "rel"))
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    policy.save_pretrained(tmp)

    for pipeline in make_orbit_wm_pre_post_processors(config):
        pipeline.save_pretrained(tmp)
    write_training_split(tmp, ds_meta, np.unique(train.episode))
    replace_dir(tmp, path)
