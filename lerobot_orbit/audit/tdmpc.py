"""The audit of a TD-MPC checkpoint: do its latent rollouts depend on how the actions are written?

Measured on horizon windows (TD-MPC's own `horizon` steps, every frame valid) of the audit
split's test episodes (`episodes="test"`, a fifth by seed) or of every episode (`"all"`). Stock
`lerobot-train` trains on every episode of its dataset, so the test split is held out only from
a run given `--dataset.episodes` without it; for windows no model saw, audit a separately
collected dataset with `all`. The world model reads it in the checkpoint's own units (its
normaliser's statistics, `trained_stats`). Per hop h = 1..H:
- `agreement`: cosine between the rollouts of the same commanded actions written in each view,
  mean and worst over windows and view pairs. The latents are centred on the pool's mean target
  latent at that hop first: TD-MPC's latents share a large common component, so raw cosines sit
  near 1 whatever the actions did;
- `retrieval`: rank of the true next latent (the target encoder's latent of the observation
  reached, among the pool's) by distance to each view's rollout, and its R@1;
- `consistency`: TD-MPC's own consistency loss per view, and its undiscounted squared error per
  hop;
- `action_effect`: how far the abs rollout moves when the window's commanded displacements are
  swapped for the next window's, from the same start (mean squared distance per hop). A model
  that ignores its actions agrees across views for nothing; this is what shows it.
  `disagreement_fraction` is the squared distance between the views' rollouts as a fraction of
  the action effect, per hop;
- with a simulator (`env`, an environment adapter with a `replay`, e.g. `pusht`), the truth
  behind the action effect: both command sequences are replayed from each window's first frame
  and encoded by the model's target encoder. `true_action_effect` is the distance between the two
  replays' latents, `effect_calibration` the model's action effect over it (1: the model moves as
  much as the world does; near 0: it ignores its actions), and `counterfactual_error` the squared
  error of the model's rollout under the swapped commands against their replay. That last one is
  TD-MPC's consistency on commands the data never showed from that start.
With `value=True`, TD-MPC's reward and value heads against the data (`value_metrics`): what its
own MPPI plans with, so a closed loop that does not push the block can be told apart from a
dynamics that does not predict it.
With `scene=True`, what the rollout knows of the scene (`scene_probe`, PushT): an MLP read-out of
the agent's position and the block's keypoints (pixels) fitted on the rolled latents of half the
pool's episodes and scored on the other half's, hop by hop, beside the error of predicting that
nothing moved and that of a read-out of the encoded frames (what the encoder carries).
The make/break verdict against a reference (the stock-trained TD-MPC) uses, per window, the
negative rank averaged over the views as the metric and 1 - cos between the views (averaged over
hops) as the dispersion, as for orbit_wm.
"""

from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from lerobot_orbit.audit.experiments import make_break_table
from lerobot_orbit.audit.protocol import split_episodes
from lerobot_orbit.core.errors import OrbitInputError
from lerobot_orbit.core.views import VIEWS
from lerobot_orbit.datasets.windows import ColumnWindowDataset
from lerobot_orbit.models.tdmpc import TDMPCOrbitConfig, TDMPCWorldModel, read_sidecar, window_view_statistics


def load_tdmpc(path: Path, dataset, flag: str = "--policy_path", rel_anchor: str | None = None):
    """(stock TDMPCPolicy in eval mode, its preprocessor, its TDMPCWorldModel) from a checkpoint.

    The view statistics come from `orbit_tdmpc.json` when the checkpoint was trained through the
    adapter, else from the dataset's windows (a stock checkpoint), with views abs and rel written
    against `rel_anchor` (default: the start of the horizon) and fed on abs's input range (no
    band). An adapter-trained checkpoint keeps its own anchor and band; asking it for another
    anchor is an error.
    """
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.policies.tdmpc.modeling_tdmpc import TDMPCPolicy

    try:
        policy = TDMPCPolicy.from_pretrained(str(path))
    except Exception as e:
        raise OrbitInputError(f"{flag}={path}: not a loadable TD-MPC checkpoint ({e}).") from e
    policy.eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(path))
    saved = read_sidecar(path)
    if saved is not None:
        orbit = TDMPCOrbitConfig(**saved["orbit"])
        means, stds, band = saved["view_mean"], saved["view_std"], saved.get("view_band", 0.0)
        if rel_anchor is not None and orbit.rel_anchor != rel_anchor:
            raise OrbitInputError(
                f"{flag}={path} was trained with rel written against --orbit.rel_anchor={orbit.rel_anchor}, "
                f"the audited model with {rel_anchor}: compare checkpoints of the same rel notation."
            )
    else:
        orbit = TDMPCOrbitConfig(mode="teacher", views=list(VIEWS), rel_anchor=rel_anchor or "start")
        means, stds = window_view_statistics(dataset.root, dataset.repo_id, policy.config.horizon, orbit)
        band = 0.0  # a stock model is fed rel on the range it was trained on
    world = TDMPCWorldModel(policy, orbit, trained_stats(pre) or dataset.meta.stats, means, stds, band)
    return policy, pre, post, world


def trained_stats(pre) -> dict | None:
    """The statistics the checkpoint's own normaliser was saved with (None if it has none).

    The world model converts between raw and normalised actions and states with them, as the
    preprocessor does, so a dataset other than the training one (a held-out collection audited
    with `--episodes=all`) is read in the units the model was trained in."""
    from lerobot.processor import NormalizerProcessorStep

    for step in getattr(pre, "steps", []):
        if isinstance(step, NormalizerProcessorStep) and step.stats:
            return {
                key: {name: torch.as_tensor(v).cpu().numpy() for name, v in feature.items()}
                for key, feature in step.stats.items()
            }
    return None


def window_pool(dataset, policy, n: int, seed: int, episodes: str = "test") -> dict:
    """A batch of `n` horizon windows from held-out episodes (no padded frame), preprocessed later."""
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    deltas = resolve_delta_timestamps(policy.config, dataset.meta)
    ds = ColumnWindowDataset(
        LeRobotDataset(dataset.repo_id, root=dataset.root, delta_timestamps=deltas, video_backend="pyav")
    )
    ep = ds.columns["episode_index"].long().reshape(-1).numpy()
    frame_ok = (ds.abs_index + policy.config.horizon < ds.ep_to[ep]).numpy()
    if episodes == "test":
        _, test_eps = split_episodes(ep, seed)
        frame_ok &= np.isin(ep, list(test_eps))
    rows = np.flatnonzero(frame_ok)
    if len(rows) < 32:
        raise OrbitInputError(f"only {len(rows)} full horizon windows in the audit pool; need >= 32.")
    rows = np.sort(np.random.default_rng(seed).choice(rows, min(n, len(rows)), replace=False))
    return ds.get_batch(torch.from_numpy(rows))


@torch.no_grad()
def rollout_metrics(world, batch: dict, views: list[str], replay=None) -> tuple[dict, dict]:
    """Per-hop agreement, retrieval and consistency (summary) and per-window samples.

    `replay` (from `TDMPCWorldModel.replay_targets`) adds the simulated truth behind the action effect."""
    rollouts = torch.stack([world.predict(batch, v) for v in views])  # (K, N, H, D)
    target = world.target(batch)  # (N, H, D)
    k, n, h, _ = rollouts.shape
    i, j = torch.triu_indices(k, k, offset=1)
    centred = rollouts - target.mean(0)  # (K, N, H, D) minus the mean latent of each hop
    cos = torch.nn.functional.cosine_similarity(centred[i], centred[j], dim=-1)  # (P, N, H)
    out = {
        "agreement_mean": cos.mean((0, 1)).tolist(),
        "agreement_worst": cos.amin((0, 1)).tolist(),
        "views": list(views),
        "hops": h,
        "n": n,
    }
    ranks = torch.empty(k, n, h)
    for hop in range(h):
        dist = torch.cdist(rollouts[:, :, hop], target[None, :, hop].expand(k, n, -1))  # (K, N, N)
        true = dist.diagonal(dim1=1, dim2=2)[..., None]
        ranks[:, :, hop] = (dist < true).sum(-1).float() + 1
    for v_i, v in enumerate(views):
        out[f"rank_{v}"] = ranks[v_i].mean(0).tolist()
        out[f"r1_{v}"] = (ranks[v_i] == 1).float().mean(0).tolist()
        out[f"consistency_{v}"] = float(world.task_loss(rollouts[v_i], target, batch))
        out[f"consistency_{v}_per_hop"] = (rollouts[v_i] - target).pow(2).mean(-1).mean(0).tolist()
    swapped = world.swapped_actions(batch)
    counterfactual = world.rollout(batch, "abs", swapped)
    effect = (rollouts[views.index("abs")] - counterfactual).pow(2).mean(-1).mean(0)  # (H,)
    out["action_effect"] = effect.tolist()
    apart = (rollouts[i] - rollouts[j]).pow(2).mean(-1).mean((0, 1))  # (H,)
    out["disagreement_fraction"] = (apart / effect).tolist()  # nan where the actions do nothing
    if replay is not None:
        factual, other = replay(batch["action"]), replay(swapped)
        true_effect = (factual - other).pow(2).mean(-1).mean(0)
        out["true_action_effect"] = true_effect.tolist()
        out["effect_calibration"] = (effect / true_effect).tolist()
        out["counterfactual_error"] = (counterfactual - other).pow(2).mean(-1).mean(0).tolist()
        out["replay_error"] = (rollouts[views.index("abs")] - factual).pow(2).mean(-1).mean(0).tolist()
    # make_break_table takes the rank (lower is better) and the dispersion, per window.
    samples = {"rank": ranks.mean((0, 2)).numpy(), "dispersion": (1 - cos).mean((0, 2)).numpy()}
    return out, samples


@torch.no_grad()
def value_metrics(dataset, policy, pre, seed: int, episodes: str = "test", chunk: int = 4096) -> dict:
    """TD-MPC's reward and value heads on every frame of the audited episodes.

    The return of frame t is `G_t = sum_k discount^k r_{t+k}` to the episode's end, the last reward
    then held for ever (`discount^(T-t) r_T / (1 - discount)`: the episode ends with the block where
    it is). Reported: the reward head's error against `next.reward` and their correlation; V(z_t) and
    the ensemble's smallest Q(z_t, a_t) against G_t (error, correlation, mean), and `v_rank_corr`:
    the mean over episodes of the rank correlation between V and G along the episode (MPPI compares
    plans from one start, so this says whether V tells a better state of the scene from a worse one).
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = ColumnWindowDataset(LeRobotDataset(dataset.repo_id, root=dataset.root, video_backend="pyav"))
    if "next.reward" not in ds.columns:
        raise OrbitInputError(f"{dataset.root}: no next.reward column; the value audit needs the reward.")
    ep = ds.columns["episode_index"].long().reshape(-1).numpy()
    keep = np.ones(len(ep), dtype=bool)
    if episodes == "test":
        _, test_eps = split_episodes(ep, seed)
        keep = np.isin(ep, list(test_eps))
    rows = np.flatnonzero(keep)
    keys = [k for k in policy.config.input_features if k in ds.columns]
    v, q, r_pred = [], [], []
    for start in range(0, len(rows), chunk):
        idx = torch.from_numpy(rows[start : start + chunk])
        batch = pre(
            {**{k: ds.columns[k][idx].float() for k in keys}, "action": ds.columns["action"][idx].float()}
        )
        z = policy.model.encode({k: batch[k] for k in keys})
        v.append(policy.model.V(z))
        q.append(policy.model.Qs(z, batch["action"]).amin(0))
        r_pred.append(policy.model.latent_dynamics_and_reward(z, batch["action"])[1])
    v, q, r_pred = (torch.cat(x).numpy().astype(np.float64) for x in (v, q, r_pred))
    reward = ds.columns["next.reward"][torch.from_numpy(rows)].reshape(-1).numpy().astype(np.float64)
    gamma, ep_kept = policy.config.discount, ep[rows]
    ret, rank_corr = np.empty_like(reward), []
    for e in np.unique(ep_kept):
        at = np.flatnonzero(ep_kept == e)  # rows are in frame order within an episode
        g = reward[at[-1]] / (1 - gamma)
        for i in at[::-1]:
            g = reward[i] + gamma * g
            ret[i] = g
        if len(at) > 2 and np.ptp(ret[at]) > 0 and np.ptp(v[at]) > 0:
            rank_corr.append(_spearman(v[at], ret[at]))

    def corr(a, b) -> float:
        return float(np.corrcoef(a, b)[0, 1]) if np.ptp(a) > 0 and np.ptp(b) > 0 else float("nan")

    return {
        "frames": len(rows),
        "episodes": int(len(np.unique(ep_kept))),
        "discount": gamma,
        "reward_mean": float(reward.mean()),
        "reward_mae": float(np.abs(r_pred - reward).mean()),
        "reward_corr": corr(r_pred, reward),
        "return_mean": float(ret.mean()),
        "v_mean": float(v.mean()),
        "v_mae": float(np.abs(v - ret).mean()),
        "v_corr": corr(v, ret),
        "q_mean": float(q.mean()),
        "q_mae": float(np.abs(q - ret).mean()),
        "q_corr": corr(q, ret),
        "v_rank_corr": float(np.mean(rank_corr)) if rank_corr else float("nan"),
    }


def fit_scene_readout(x: Tensor, y: Tensor, steps: int, seed: int):
    """An MLP (256 x 2) from latents (N, D) to the scene (N, 18) in pixels: `steps` Adam steps of
    256 on standardised targets. Returns the read-out as a function of latents (..., D)."""
    torch.manual_seed(seed)
    net = torch.nn.Sequential(
        torch.nn.Linear(x.shape[-1], 256),
        torch.nn.ELU(),
        torch.nn.Linear(256, 256),
        torch.nn.ELU(),
        torch.nn.Linear(256, 18),
    )
    mean, std = y.mean(0), y.std(0).clamp_min(1e-3)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(seed)
    with torch.enable_grad():
        for _ in range(steps):
            i = torch.randint(0, len(x), (256,), generator=generator)
            loss = (net(x[i]) - (y[i] - mean) / std).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    return lambda z: net(z) * std + mean


def scene_probe(
    dataset, policy, pre, world, seed: int, episodes: str = "test", windows: int = 4000, steps: int = 3000
) -> dict:
    """Per hop h = 1..H, the agent's and the block keypoints' mean error (px) of a read-out of the
    abs rollout's latent, and of the start scene taken as the prediction (`still_*`: no motion).

    Two read-outs (`fit_scene_readout`), each fitted on the windows of half the pool's episodes and
    scored on the other half's: one on the rolled latents of every hop (`agent_px`, `block_px`:
    what the rollout carries), one on the encoded latents of every frame of the windows
    (`encoded_*`: what TD-MPC's encoder carries, the floor a rollout could reach). PushT only: the
    scene is observation.state (the agent) then observation.environment_state (8 block keypoints)."""
    raw = window_pool(dataset, policy, windows, seed, episodes)
    if raw["observation.environment_state"].shape[-1] != 16:
        raise OrbitInputError("the scene probe reads PushT's 8 block keypoints (environment_state of 16).")
    scene = torch.cat([raw["observation.state"], raw["observation.environment_state"]], -1).float()
    batch = pre(dict(raw))
    keys = list(policy.config.input_features)
    with torch.no_grad():
        encoded = world.encode({k: batch[k].flatten(0, 1) for k in keys}).reshape(*scene.shape[:2], -1)
        rolled = world.predict(batch, "abs")  # (N, H, D)
    ep = raw["episode_index"].reshape(len(scene), -1)[:, 0].long().numpy()
    eps = np.unique(ep)
    fit = torch.from_numpy(np.isin(ep, np.random.default_rng(seed).choice(eps, len(eps) // 2, replace=False)))
    if fit.all() or not fit.any():
        raise OrbitInputError("the scene probe needs windows from at least two episodes.")
    d = rolled.shape[-1]
    read_rolled = fit_scene_readout(rolled[fit].reshape(-1, d), scene[fit, 1:].reshape(-1, 18), steps, seed)
    read_encoded = fit_scene_readout(encoded[fit].reshape(-1, d), scene[fit].reshape(-1, 18), steps, seed)
    test_scene = scene[~fit]

    def errors(pred: Tensor, truth: Tensor) -> tuple[list[float], list[float]]:
        err = (pred - truth).reshape(*pred.shape[:2], 9, 2).norm(dim=-1)  # (M, hops, 9)
        return err[..., 0].mean(0).tolist(), err[..., 1:].mean((0, 2)).tolist()

    with torch.no_grad():
        agent, block = errors(read_rolled(rolled[~fit]), test_scene[:, 1:])
        enc_agent, enc_block = errors(read_encoded(encoded[~fit]), test_scene)
    still = test_scene[:, :1].expand(-1, test_scene.shape[1] - 1, -1)
    still_agent, still_block = errors(still, test_scene[:, 1:])
    return {
        "windows_fit": int(fit.sum()),
        "windows_test": int((~fit).sum()),
        "encoded_agent_px": float(np.mean(enc_agent)),
        "encoded_block_px": float(np.mean(enc_block)),
        "agent_px": agent,
        "block_px": block,
        "still_agent_px": still_agent,
        "still_block_px": still_block,
    }


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def audit_tdmpc(
    policy_path: Path,
    dataset,
    n: int,
    seed: int,
    reference_path: Path | None = None,
    episodes: str = "test",
    env: str | None = None,
    value: bool = False,
    scene: bool = False,
    scene_steps: int = 3000,
) -> dict:
    """The TD-MPC audit's results (see the module docstring), and make/break against a reference.

    `env`: an environment adapter with a simulator replay (`pusht`) for the simulated action effect.
    `value`: also TD-MPC's reward and value heads against the data (`value_metrics`).
    `scene`: also what the rollout knows of the scene (`scene_probe`, its read-out fitted over
    `scene_steps`).
    """
    policy, pre, _, world = load_tdmpc(policy_path, dataset)
    batch = pre(window_pool(dataset, policy, n, seed, episodes))
    views = list(VIEWS)
    replay = world.replay_targets(batch, env) if env else None
    metrics, samples = rollout_metrics(world, batch, views, replay)
    orbit = {"mode": world.orbit.mode, "lambda": world.orbit.lambda_, "rel_anchor": world.orbit.rel_anchor}
    results = {"model": metrics, "orbit": orbit}
    if value:
        results["value"] = value_metrics(dataset, policy, pre, seed, episodes)
    if scene:
        results["scene"] = scene_probe(dataset, policy, pre, world, seed, episodes, steps=scene_steps)
    if reference_path is not None:
        ref_policy, ref_pre, _, ref_world = load_tdmpc(
            reference_path, dataset, "--reference_path", rel_anchor=world.orbit.rel_anchor
        )
        ref_batch = ref_pre(window_pool(dataset, ref_policy, n, seed, episodes))
        ref_replay = ref_world.replay_targets(ref_batch, env) if env else None
        ref_metrics, ref_samples = rollout_metrics(ref_world, ref_batch, views, ref_replay)
        results["reference"] = ref_metrics
        if value:
            results["reference_value"] = value_metrics(dataset, ref_policy, ref_pre, seed, episodes)
        if scene:
            results["reference_scene"] = scene_probe(
                dataset, ref_policy, ref_pre, ref_world, seed, episodes, steps=scene_steps
            )
        results["make_break"] = make_break_table({"teacher": [ref_samples], "model": [samples]})
    return results
