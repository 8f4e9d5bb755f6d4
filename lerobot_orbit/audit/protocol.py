"""The offline protocol of the paper's appendix A on cached latents.

Pairs (z_t, window a_{t:t+Delta}, s_t, z_{t+Delta}) are cut from every episode; splits are
episode-disjoint; n_train = 1200 pairs, n_test = 384 (the retrieval pool); 800 steps; the seed
controls the split, the initialisation and the batching. Models:

- `teacher` (abs only), `orbit_mean` (student of the teacher's normalised orbit mean),
- `lambda_<x>`: both views with Eq. (repair) at lambda = x (`lambda_0` is pooled training).
"""

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from lerobot_orbit.audit.metrics import (
    action_selection,
    agreement_stats,
    candidate_indices,
    recall_at_k,
    retrieval_ranks,
    rollout_agreement,
)
from lerobot_orbit.core.config import TEMPERATURE, OrbitConfig
from lerobot_orbit.core.loss import orbit_objective
from lerobot_orbit.core.steps import step_timer
from lerobot_orbit.core.views import HORIZON_S, VIEWS, WINDOW_POINTS, to_view  # noqa: F401  (re-exported)
from lerobot_orbit.models.predictor import LR, OrbitPredictor, PredictorConfig, view_statistics

log = logging.getLogger(__name__)


# The paper's protocol budget (appendix A): one source for every CLI and preset default.
N_TRAIN = 1200  # training pairs
N_TEST = 384  # the retrieval pool
SEEDS = (0, 1, 2)
LONG_STEPS = 8000  # the optimisation axis (800 vs 8000 steps)


@dataclass
class Budget:
    """The protocol's budget, one group for the CLIs that train protocol models (`--budget.X`):
    lerobot-orbit-ablate and lerobot-orbit-axes, and the presets that shrink it."""

    # Split, initialisation and batching seeds; every result is a mean over them.
    seeds: list[int] = field(default_factory=lambda: list(SEEDS))
    # Training pairs per seed and the retrieval pool (32-candidate selection needs >= 32).
    n_train: int = N_TRAIN
    n_test: int = N_TEST
    # Delta in seconds and points per window; fps comes from the dataset.
    horizon_s: float = HORIZON_S
    window_points: int = WINDOW_POINTS
    # The long arm of the optimisation axis (800 vs long_steps training steps).
    long_steps: int = LONG_STEPS

    def validate(self) -> None:
        if not self.seeds:
            raise ValueError("--budget.seeds must name at least one seed.")
        if self.n_train < 1:
            raise ValueError(f"--budget.n_train must be >= 1, got {self.n_train}.")
        if self.n_test < 32:
            raise ValueError(f"--budget.n_test must be >= 32 (32-candidate selection), got {self.n_test}.")
        if self.horizon_s <= 0 or self.window_points < 2:
            raise ValueError(
                f"need --budget.horizon_s > 0 and --budget.window_points >= 2, got "
                f"{self.horizon_s} and {self.window_points}."
            )


@dataclass
class Pairs:
    """Samples of the protocol; every field has N rows (chains: N x hops)."""

    z: Tensor  # (N, D) raw latent at t
    z_next: Tensor  # (N, D) raw latent at t + Delta
    windows: Tensor  # (N, T, A) absolute action window
    state: Tensor  # (N, S) state at t
    episode: np.ndarray  # (N,)
    index: np.ndarray  # (N,) global frame index of t

    def take(self, idx: np.ndarray) -> "Pairs":
        return Pairs(
            self.z[idx],
            self.z_next[idx],
            self.windows[idx],
            self.state[idx],
            self.episode[idx],
            self.index[idx],
        )

    def __len__(self) -> int:
        return len(self.index)


@dataclass
class Chains:
    """Rollout chains: z at the start, and per hop the window and the state (H hops)."""

    z0: Tensor  # (N, D)
    windows: Tensor  # (N, H, T, A)
    state: Tensor  # (N, H, S)
    z_final: Tensor  # (N, D) latent after H hops


def build_pairs(
    latents: Tensor,
    actions: Tensor,
    states: Tensor,
    episode: np.ndarray,
    episode_last: np.ndarray,
    horizon: int,
    offsets: Sequence[int],
    hops: int = 1,
) -> tuple[Pairs, np.ndarray]:
    """Every frame t with t + hops * horizon inside its episode, for windows at t + offsets.

    Returns the pairs (one hop) and, per pair, whether a chain of `hops` hops fits.
    """
    n = len(latents)
    t = np.arange(n)
    ok = t + horizon <= episode_last
    idx = t[ok]
    off = torch.as_tensor(list(offsets))
    windows = actions[torch.as_tensor(idx)[:, None] + off]
    pairs = Pairs(latents[idx], latents[idx + horizon], windows, states[idx], episode[idx], idx)
    chain_ok = idx + hops * horizon <= episode_last[idx]
    return pairs, chain_ok


def split_episodes(episodes: np.ndarray, seed: int, test_fraction: float = 0.2) -> tuple[set, set]:
    """Episode-disjoint train/test split of the episode ids, shuffled by `seed`."""
    ids = np.unique(episodes)
    rng = np.random.default_rng(seed)
    rng.shuffle(ids)
    n_test = max(1, int(round(test_fraction * len(ids))))
    return set(ids[n_test:].tolist()), set(ids[:n_test].tolist())


def sample_split(
    pairs: Pairs, seed: int, n_train: int, n_test: int, test_fraction: float = 0.2, clip: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of n_train pairs from train episodes and n_test from test episodes.

    With `clip`, sizes shrink to what the split holds instead of raising.
    """
    train_eps, test_eps = split_episodes(pairs.episode, seed, test_fraction)
    rng = np.random.default_rng(seed + 10_000)
    tr = np.flatnonzero(np.isin(pairs.episode, list(train_eps)))
    te = np.flatnonzero(np.isin(pairs.episode, list(test_eps)))
    if clip:
        n_train, n_test = min(n_train, len(tr)), min(n_test, len(te))
    if len(tr) < n_train or len(te) < n_test:
        raise ValueError(
            f"not enough pairs for n_train={n_train}, n_test={n_test}: the split has {len(tr)} train and "
            f"{len(te)} test pairs. Collect more episodes or lower --budget.n_train / --budget.n_test."
        )
    return rng.choice(tr, n_train, replace=False), rng.choice(te, n_test, replace=False)


def make_chains(
    latents: Tensor,
    actions: Tensor,
    states: Tensor,
    starts: np.ndarray,
    horizon: int,
    offsets: Sequence[int],
    hops: int,
) -> Chains:
    """Rollout chains from global start frames: hop h covers [t + h*Delta, t + (h+1)*Delta]."""
    off = torch.as_tensor(list(offsets))
    hop_t = torch.as_tensor(starts)[:, None] + horizon * torch.arange(hops)[None]  # (N, H)
    windows = actions[hop_t[..., None] + off]  # (N, H, T, A)
    return Chains(latents[starts], windows, states[hop_t], latents[starts + hops * horizon])


@dataclass
class TrainSettings:
    """How the protocol trains a predictor on latents (`--train.*` of lerobot-orbit-ablate / -axes)."""

    steps: int = 800
    batch_size: int = 256
    lr: float = LR
    # InfoNCE temperature; the policy's is --policy.orbit.temperature (same default).
    temperature: float = TEMPERATURE
    # The MLP, the same dataclass as the policy's --policy.predictor.
    predictor: PredictorConfig = field(default_factory=PredictorConfig)


def new_predictor(train: Pairs, settings: TrainSettings, seed: int, views=VIEWS) -> OrbitPredictor:
    """A predictor initialised by `seed`, with train-split centring and per-view window statistics."""
    if settings.predictor.frame != "world":
        raise ValueError(
            "--train.predictor.frame: the protocol's predictor reads sphere latents in table "
            "coordinates; the block frame is the control policy's (--policy.predictor.frame=block)."
        )
    torch.manual_seed(seed)
    model = OrbitPredictor(
        train.z.shape[1],
        train.windows.shape[-1],
        train.windows.shape[1],
        views,
        settings.predictor.hidden_dim,
        settings.predictor.depth,
        settings.predictor.activation,
    )
    model.set_statistics(train.z.mean(0), *view_statistics(train.windows, train.state, views))
    return model


def batch_objective(
    model: OrbitPredictor,
    teacher: OrbitPredictor | None,
    z: Tensor,
    y: Tensor,
    w: Tensor,
    orbit: OrbitConfig,
) -> Tensor:
    """Eq. (repair) on one batch; all trained views go through the MLP in one batched pass.

    w: (K, B, T, A) windows written in the model's view order (`model.views`).
    """
    order, views = model.views, orbit.views
    if orbit.mode == "teacher":

        def predict(v):
            return model(z, w[order.index(v)], v)
    else:
        preds = model.forward_views(z, w[[order.index(v) for v in views]], views)

        def predict(v):
            return preds[views.index(v)]

    teacher_predict = None if teacher is None else (lambda v: teacher(z, w[order.index(v)], v))
    loss, _ = orbit_objective(predict, y, orbit=orbit, teacher_predict=teacher_predict)
    return loss


@torch.enable_grad()  # a caller may have switched autograd off (plan-eval does)
def train_predictor(
    train: Pairs,
    mode: str,
    lambda_: float,
    settings: TrainSettings,
    seed: int,
    teacher: OrbitPredictor | None = None,
    progress: Callable[[int, float], None] | None = None,
    views: Sequence[str] = VIEWS,
) -> OrbitPredictor:
    """Train one predictor with Eq. (repair) in `mode` (teacher / pooled / repaired / orbit_mean).

    `views` (K >= 2, `abs` first) are the notations the model knows; all are trained on except
    in `teacher` mode (abs only). K > 2 is Eq. (repair) over every pair of them.
    """
    all_views = list(views)
    model = new_predictor(train, settings, seed, all_views)
    orbit = OrbitConfig(
        views=["abs"] if mode == "teacher" else all_views,
        mode=mode,
        lambda_=lambda_,
        task="infonce",
        temperature=settings.temperature,
    )
    opt = torch.optim.Adam(model.parameters(), lr=settings.lr)
    gen = torch.Generator().manual_seed(seed + 20_000)
    z_all, y_all = model.embed(train.z), model.embed(train.z_next)
    written = torch.stack([to_view(train.windows, train.state, v) for v in all_views])  # (K, N, T, A)
    bs = min(settings.batch_size, len(train))
    timer = step_timer("audit predictor")
    for step in range(settings.steps):
        idx = torch.randperm(len(train), generator=gen)[:bs]
        loss = batch_objective(
            model,
            teacher,
            z_all[idx],
            y_all[idx],
            written[:, idx],
            orbit,
        )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        timer.lap()
        if progress:
            progress(step, float(loss))
    return model.eval()


@torch.no_grad()
def evaluate(
    model: OrbitPredictor,
    test: Pairs,
    chains: Chains | None,
    seed: int,
    n_candidates: int = 32,
    canonical: str = "abs",
    heldout: str = "rel",
) -> dict[str, object]:
    """Every per-model metric of the protocol on the test pool."""
    z, y = model.embed(test.z), model.embed(test.z_next)
    preds = torch.stack([model(z, to_view(test.windows, test.state, v), v) for v in (canonical, heldout)])
    ranks = {v: retrieval_ranks(p, y) for v, p in zip((canonical, heldout), preds, strict=True)}
    cands = candidate_indices(len(test), n_candidates, torch.Generator().manual_seed(seed + 30_000))
    out: dict[str, object] = {
        "rank_canon": float(ranks[canonical].float().mean()),
        "rank_heldout": float(ranks[heldout].float().mean()),
        "r10_canon": recall_at_k(ranks[canonical]),
        "r10_heldout": recall_at_k(ranks[heldout]),
        **agreement_stats(preds),
        "select_canon": action_selection(model, z, y, test.windows, test.state, canonical, cands),
        "select_heldout": action_selection(model, z, y, test.windows, test.state, heldout, cands),
    }
    out["collapse"] = out["rank_heldout"] / out["rank_canon"]
    if chains is not None:
        out["rollout"] = rollout_agreement(
            model, model.embed(chains.z0), chains.windows, chains.state, (canonical, heldout)
        )
    return out


@torch.no_grad()
def per_sample(model: OrbitPredictor, test: Pairs) -> dict[str, np.ndarray]:
    """Per-test-sample rank (mean over views) and dispersion (1 - cos), for make/break."""
    z, y = model.embed(test.z), model.embed(test.z_next)
    preds = torch.stack([model(z, to_view(test.windows, test.state, v), v) for v in VIEWS])
    ranks = torch.stack([retrieval_ranks(p, y) for p in preds]).float().mean(0)
    cos = torch.nn.functional.cosine_similarity(preds[0], preds[1], dim=-1)
    return {"rank": ranks.numpy(), "dispersion": (1 - cos).numpy()}


@torch.no_grad()
def retrievals(model: OrbitPredictor, test: Pairs) -> dict[str, np.ndarray]:
    """For the montage: index of the retrieved pool item per view (N,), and the true index."""
    z, y = model.embed(test.z), model.embed(test.z_next)
    out = {}
    for v in VIEWS:
        p = model(z, to_view(test.windows, test.state, v), v)
        out[v] = (
            (torch.nn.functional.normalize(p, dim=-1) @ torch.nn.functional.normalize(y, dim=-1).T)
            .argmax(1)
            .numpy()
        )
    return out
