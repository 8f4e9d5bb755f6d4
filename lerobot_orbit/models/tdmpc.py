"""LeRobot's own TD-MPC trained with Eq. (repair), through the loss's written protocol.

TD-MPC's TOLD model rolls a latent forward under per-step actions
(`model.latent_dynamics(z, a)`) and trains that rollout with a latent consistency loss against
its target encoder. `TDMPCWorldModel` presents it as an `ActionConditionedWorldModel`:

- `predict(batch, view)`: the latent rollout (B, H, D) of the horizon's actions written in
  `view` (`rel` against the state at the start of the horizon, `exclude_dims` kept absolute);
- `target(batch)`: the target encoder's latents of the next H observations (B, H, D);
- `task_loss(pred, target, batch)`: TD-MPC's own consistency loss (hops discounted by
  `temporal_decay_coeff`, padded frames masked). The protocol grew by this one optional method:
  a plain MSE could not say which frames are padding nor how TD-MPC weighs far hops.

`orbit_forward` is the training loss: TD-MPC's stock `forward` (consistency on `abs`, reward,
Q, V and pi losses, all unchanged) with its consistency term replaced by Eq. (repair) over the
views. With one view (or `--orbit.mode=teacher`) it is exactly the stock loss. Nothing of the
adapter enters the module tree, so the checkpoint is a plain `tdmpc` one: stock
`TDMPCPolicy.from_pretrained` loads it and stock `lerobot-eval` runs it. The orbit settings and
the view statistics are written beside it in `orbit_tdmpc.json`.

Each non-`abs` view is moved to the `abs` window's per-dimension mean and spread (measured on
the dataset's horizon windows by `view_statistics`, the function orbit_wm and the protocol use),
normalised by TD-MPC's own action normaliser, then shifted into a band of its own: view k of
`--orbit.views` (abs is k = 0) is offset by `view_band * k` (VIEW_BAND = 3, so rel lies around
[2, 4] beside abs's [-1, 1]). The dynamics then sees which notation it reads without a wider
input, so the checkpoint keeps stock TD-MPC's shapes. `abs` is exactly what stock TD-MPC reads.
Why the band: with the views moved onto the same range, one input `a` meant two different
actions (an absolute target, or a delta from the state) and pooled training paid for it on
`abs` (README, TD-MPC section).
"""

import json
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np
import torch
from lerobot.configs import NormalizationMode
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from torch import Tensor

from lerobot_orbit.core.adapters import adapters, env_adapter
from lerobot_orbit.core.config import OrbitConfig
from lerobot_orbit.core.errors import OrbitInputError
from lerobot_orbit.core.io import atomic_write_json
from lerobot_orbit.core.loss import OrbitLoss
from lerobot_orbit.core.views import from_view, to_view
from lerobot_orbit.datasets.reading import episode_last_index, open_dataset, read_columns, sample_anchors
from lerobot_orbit.models.predictor import view_statistics
from lerobot_orbit.planning import costs
from lerobot_orbit.planning.config import CostFn

SIDECAR = "orbit_tdmpc.json"
REL_ANCHORS: tuple[str, ...] = ("start", "step")


@dataclass
class TDMPCOrbitConfig(OrbitConfig):
    """The orbit group of a TD-MPC run (`--orbit.*` with `--policy.type=tdmpc`): the shared
    fields plus the three that only TD-MPC's per-step latent rollout and its simulator-backed
    supervision read."""

    # Which state `rel` is written against. start: every action of a horizon against the state
    # at its start (the paper's, and orbit_wm's). step: each action against the state at its own
    # step (TD-MPC's latent rollout reads one action per step).
    rel_anchor: str = "start"
    # An environment adapter with a simulator replay (pusht). Each batch's swapped commands are
    # replayed from the window's first frame and their rollout is trained with TD-MPC's
    # consistency loss (counterfactual supervision). Needs the simulator while training.
    counterfactual: str | None = None
    # Weight of that supervision against the data's own consistency loss (both also scaled by
    # TD-MPC's consistency_coeff; 1: a swapped window counts as much as a recorded one).
    counterfactual_weight: float = 1.0

    def validate(self) -> None:
        super().validate()
        if self.rel_anchor not in REL_ANCHORS:
            raise ValueError(
                f"Unknown --orbit.rel_anchor={self.rel_anchor!r}; expected one of {list(REL_ANCHORS)}."
            )
        if self.counterfactual_weight < 0:
            raise ValueError(f"--orbit.counterfactual_weight must be >= 0, got {self.counterfactual_weight}.")
        if self.counterfactual is None and self.counterfactual_weight != 1.0:
            raise ValueError(
                "--orbit.counterfactual_weight weights the counterfactual supervision; set "
                "--orbit.counterfactual=pusht as well, or drop the weight."
            )
        if self.counterfactual is not None:
            known = adapters()
            adapter = known.get(self.counterfactual)
            if adapter is None or adapter.replay is None:
                with_replay = sorted(k for k, a in known.items() if a.replay is not None)
                raise ValueError(
                    f"--orbit.counterfactual={self.counterfactual!r} needs an environment adapter with a "
                    f"simulator replay; these have one: {with_replay}."
                )


def tdmpc_orbit(orbit: OrbitConfig) -> TDMPCOrbitConfig:
    """`orbit` as TD-MPC's group: a shared `OrbitConfig` gets TD-MPC's defaults for the rest."""
    return orbit if isinstance(orbit, TDMPCOrbitConfig) else TDMPCOrbitConfig(**asdict(orbit))


# Offset between the views' input bands in TD-MPC's normalised action space (abs: [-1, 1]).
VIEW_BAND = 3.0


class FeatureScale:
    """One feature's LeRobot normalisation (IDENTITY, MEAN_STD or MIN_MAX) and its inverse."""

    def __init__(self, mode: NormalizationMode, stats: dict, eps: float = 1e-8):
        self.mode = mode
        if mode is NormalizationMode.MIN_MAX:
            lo, hi = (torch.as_tensor(np.asarray(stats[k]), dtype=torch.float32) for k in ("min", "max"))
            width = hi - lo
            self.shift, self.scale = lo, torch.where(width == 0, torch.full_like(width, eps), width) / 2
            self.offset = 1.0
        elif mode is NormalizationMode.MEAN_STD:
            self.shift = torch.as_tensor(np.asarray(stats["mean"]), dtype=torch.float32)
            self.scale, self.offset = (
                torch.as_tensor(np.asarray(stats["std"]), dtype=torch.float32) + eps,
                0.0,
            )
        elif mode is NormalizationMode.IDENTITY:
            self.shift, self.scale, self.offset = torch.zeros(()), torch.ones(()), 0.0
        else:
            raise OrbitInputError(f"the TD-MPC adapter handles IDENTITY, MEAN_STD and MIN_MAX, not {mode}.")

    def raw(self, x: Tensor) -> Tensor:
        return (x + self.offset) * self.scale.to(x) + self.shift.to(x)

    def normalise(self, x: Tensor) -> Tensor:
        return (x - self.shift.to(x)) / self.scale.to(x) - self.offset


class TDMPCWorldModel:
    """A `TDMPCPolicy` seen as an `ActionConditionedWorldModel` (not an `nn.Module` of its own).

    Args:
        policy: the TD-MPC policy being trained (its modules and config are used as they are).
        orbit: the `TDMPCOrbitConfig` (views, exclude_dims, action_to_state, rel_anchor, ...).
        dataset_stats: the dataset's per-feature statistics (what TD-MPC's normaliser uses).
        view_mean, view_std: per-view raw window statistics {view: (A,)}.
        view_band: offset between the views' input bands (0: every view on abs's range, as
            checkpoints trained before the band read rel).
    """

    def __init__(
        self,
        policy,
        orbit,
        dataset_stats: dict,
        view_mean: dict,
        view_std: dict,
        view_band: float = VIEW_BAND,
    ):
        self.policy, self.orbit, self.view_band = policy, tdmpc_orbit(orbit), float(view_band)
        self.dataset_stats = dataset_stats
        norm = policy.config.normalization_mapping
        self.action_scale = FeatureScale(NormalizationMode(norm["ACTION"]), dataset_stats[ACTION])
        self.action_min, self.action_max = (
            torch.as_tensor(np.asarray(dataset_stats[ACTION][k]), dtype=torch.float32) for k in ("min", "max")
        )
        self.state_scale = FeatureScale(NormalizationMode(norm["STATE"]), dataset_stats[OBS_STATE])
        self.view_mean = {v: torch.as_tensor(m, dtype=torch.float32) for v, m in view_mean.items()}
        self.view_std = {v: torch.as_tensor(s, dtype=torch.float32) for v, s in view_std.items()}
        missing = [v for v in orbit.views if v not in self.view_mean]
        if missing:
            raise OrbitInputError(f"no view statistics for {missing}; they cover {list(self.view_mean)}.")

    # Actions -----------------------------------------------------------------------------------
    def band(self, view: str) -> float:
        """The input offset of `view`: view_band x its index in `--orbit.views` (abs: 0)."""
        if view == "abs":
            return 0.0
        others = [v for v in self.orbit.views if v != "abs"]
        return self.view_band * (others.index(view) + 1 if view in others else len(others) + 1)

    def view_kwargs(self) -> dict:
        return {"exclude_dims": self.orbit.exclude_dims, "action_to_state": self.orbit.action_to_state}

    def raw_state(self, batch: dict) -> Tensor:
        """The state at the start of the horizon (B, S), in the dataset's units."""
        state = batch[OBS_STATE]
        return self.state_scale.raw(state[:, 0] if state.ndim == 3 else state)

    def step_states(self, batch: dict, steps: int) -> Tensor:
        """The state at each of the horizon's first `steps` steps (B, steps, S), in the dataset's units."""
        return self.state_scale.raw(batch[OBS_STATE][:, :steps])

    def to_model_input(self, raw_v: Tensor, view: str) -> Tensor:
        """Raw actions written in `view` -> what TD-MPC's dynamics reads for that view."""
        if view == "abs":
            return self.action_scale.normalise(raw_v)
        mean_a, std_a = self.view_mean["abs"].to(raw_v), self.view_std["abs"].to(raw_v)
        moved = (raw_v - self.view_mean[view].to(raw_v)) / self.view_std[view].to(raw_v) * std_a + mean_a
        return self.action_scale.normalise(moved) + self.band(view)

    def from_model_input(self, x: Tensor, view: str) -> Tensor:
        """Inverse of `to_model_input`: raw actions in `view` from the model's input space."""
        if view == "abs":
            return self.action_scale.raw(x)
        moved = self.action_scale.raw(x - self.band(view))
        mean_a, std_a = self.view_mean["abs"].to(x), self.view_std["abs"].to(x)
        return (moved - mean_a) / std_a * self.view_std[view].to(x) + self.view_mean[view].to(x)

    def view_actions(self, batch: dict, view: str) -> Tensor:
        """The horizon's actions (B, H, A) written in `view`, in the model's input space."""
        action = batch[ACTION]
        if view == "abs":
            return action  # exactly what stock TD-MPC reads
        raw_abs = self.action_scale.raw(action)
        if self.orbit.rel_anchor == "step":  # each step's action against that step's own state
            b, h, a = raw_abs.shape
            state = self.step_states(batch, h).reshape(b * h, -1)
            raw_v = to_view(raw_abs.reshape(b * h, a), state, view, **self.view_kwargs()).reshape(b, h, a)
        else:
            raw_v = to_view(raw_abs, self.raw_state(batch), view, **self.view_kwargs())
        return self.to_model_input(raw_v, view)

    def execute(self, x: Tensor, state_raw: Tensor, view: str) -> Tensor:
        """A planned action (B, A) in `view`'s model space -> the absolute target to execute."""
        return from_view(self.from_model_input(x, view), state_raw, view, **self.view_kwargs())

    # The protocol ------------------------------------------------------------------------------
    def observations(self, batch: dict, frames: slice) -> dict:
        obs = {k: v for k, v in batch.items() if k.startswith("observation.") and not k.endswith("_is_pad")}
        if self.policy.config.image_features:
            obs["observation.image"] = batch[next(iter(self.policy.config.image_features))]
        return {k: v[:, frames] for k, v in obs.items()}

    def once(self, key, compute):
        """`compute()`, computed once per training step: `orbit_forward` opens `step_cache` for a
        step's loss terms, which share rollouts, targets and swapped commands through it."""
        step = getattr(self, "step_cache", None)
        if step is None:
            return compute()
        if key not in step:
            step[key] = compute()
        return step[key]

    def predict(self, batch: dict, action_view: str) -> Tensor:
        return self.once(("predict", action_view), lambda: self.rollout(batch, action_view))

    def rollout(self, batch: dict, action_view: str, actions: Tensor | None = None) -> Tensor:
        """The latent rollout (B, H, D) from the window's first observation under its actions in
        `action_view` (or under `actions`, already in the model's input space)."""
        model = self.policy.model
        actions = self.view_actions(batch, action_view) if actions is None else actions
        current = {k: v[:, 0] for k, v in self.observations(batch, slice(0, 1)).items()}
        z = model.encode(current)
        rollout = []
        for t in range(actions.shape[1]):
            z = model.latent_dynamics(z, actions[:, t])
            rollout.append(z)
        return torch.stack(rollout, dim=1)

    def target(self, batch: dict) -> Tensor:
        return self.once("target", lambda: self.encode_target(self.observations(batch, slice(1, None))))

    @torch.no_grad()
    def encode_target(self, observations: dict) -> Tensor:
        return self.policy.model_target.encode(observations)

    def swapped_actions(self, batch: dict) -> Tensor:
        """Each window's start with the next window's commanded displacements (B, H, A), written
        in abs in the model's input space: other actions, as plausible from here as the real ones
        (kept inside the dataset's action range)."""
        return self.once("swapped", lambda: self._swapped_actions(batch))

    def _swapped_actions(self, batch: dict) -> Tensor:
        raw = self.action_scale.raw(batch[ACTION])
        state = self.raw_state(batch)
        rel = to_view(raw, state, "rel", **self.view_kwargs()).roll(1, dims=0)
        swapped = from_view(rel, state, "rel", **self.view_kwargs())
        swapped = swapped.clamp(self.action_min.to(swapped), self.action_max.to(swapped))
        return self.action_scale.normalise(swapped)

    def counterfactual(self, batch: dict) -> Tensor:
        """The abs rollout (B, H, D) under `swapped_actions`."""
        return self.once("counterfactual", lambda: self.rollout(batch, "abs", self.swapped_actions(batch)))

    def replay_targets(self, batch: dict, env: str):
        """A function: actions (B, H, A) in the model's abs input space -> the target encoder's
        latents (B, H, D) of the frames the simulator of `env` reaches from each window's first
        frame under them."""

        adapter = env_adapter(env)
        if adapter.replay is None:
            raise OrbitInputError(f"environment adapter {env!r} has no simulator replay.")
        if OBS_ENV_STATE not in batch or OBS_ENV_STATE not in self.dataset_stats:
            raise OrbitInputError(f"a replay needs {OBS_ENV_STATE} in the data to set the simulator's state.")
        mode = NormalizationMode(self.policy.config.normalization_mapping["ENV"])
        env_scale = FeatureScale(mode, self.dataset_stats[OBS_ENV_STATE])
        state = self.raw_state(batch).detach().cpu().numpy()
        env_state = env_scale.raw(batch[OBS_ENV_STATE][:, 0]).detach().cpu().numpy()

        def targets(actions: Tensor) -> Tensor:
            raw = self.action_scale.raw(actions).detach().cpu().numpy()
            frames = adapter.replay(state, env_state, raw)
            obs = {
                OBS_STATE: self.state_scale.normalise(torch.from_numpy(frames[OBS_STATE])),
                OBS_ENV_STATE: env_scale.normalise(torch.from_numpy(frames[OBS_ENV_STATE])),
            }
            return self.encode_target({k: v.to(actions) for k, v in obs.items()})

        return targets

    def counterfactual_loss(self, batch: dict, env: str) -> Tensor:
        """`--orbit.counterfactual=<env>`: TD-MPC's consistency loss on the `counterfactual`
        rollout against the simulator's replay of the swapped commands."""
        target = self.replay_targets(batch, env)(self.swapped_actions(batch))
        return self.task_loss(self.counterfactual(batch), target, batch)

    # Planning (the verbs the control planner reads, as orbit_wm's world model has them) --------
    @torch.no_grad()
    def encode(self, observation: dict) -> Tensor:
        """TD-MPC's latent (B, D) of a preprocessed (normalised) observation {key: (B, ...)}."""
        return self.policy.model.encode(observation)

    @torch.no_grad()
    def outcome(
        self,
        z: Tensor,
        windows_abs: Tensor,
        anchor: Tensor,
        notation: str,
        hops: int = 1,
        every_hop: bool = False,
    ) -> Tensor:
        """The latent (N, D) after rolling `latent_dynamics` from z (N, D) under each absolute
        window (N, T, A), the commands written in `notation` against `anchor` (N, A), the raw
        state the plan starts from. `hops` is orbit_wm's and must be 1 here."""
        if hops != 1 or every_hop:
            raise ValueError("a TD-MPC rolls its dynamics one step at a time: plan it with hops=1.")
        if notation != "abs" and self.orbit.rel_anchor != "start":
            raise OrbitInputError(
                "this TD-MPC reads rel against each step's own state (--orbit.rel_anchor=step), which "
                "an open-loop plan does not know: plan it in abs, or train it with rel_anchor=start."
            )
        actions = self.to_model_input(to_view(windows_abs, anchor, notation, **self.view_kwargs()), notation)
        for t in range(actions.shape[1]):
            z = self.policy.model.latent_dynamics(z, actions[:, t])
        return z

    def cost(self, goal: Tensor, *args, **kwargs) -> CostFn:
        """The squared distance to the goal's latent (D,): TD-MPC's latent has no part that says
        where the block is, so a goal is a whole observation (the agent included)."""
        return costs.squared_distance(goal)

    def task_loss(self, pred: Tensor, target: Tensor, batch: dict) -> Tensor:
        """TD-MPC's consistency loss on one view's rollout (B, H, D)."""
        h = pred.shape[1]
        decay = self.policy.config.temporal_decay_coeff ** torch.arange(h, device=pred.device)
        state_pad = batch[f"{OBS_STATE}_is_pad"]
        valid = ~state_pad[:, :1] & ~batch["action_is_pad"] & ~state_pad[:, 1:]
        per_hop = (pred - target).pow(2).mean(-1) * decay[None] * valid
        return per_hop.sum(1).mean()


def orbit_forward(world_model: TDMPCWorldModel, loss_fn: OrbitLoss, batch: dict, reduction: str = "mean"):
    """TD-MPC's stock loss with its consistency term replaced by Eq. (repair) over the views."""
    from lerobot.policies.tdmpc.modeling_tdmpc import TDMPCPolicy

    if reduction != "mean":
        raise ValueError("the orbit TD-MPC loss is a batch mean; per-sample losses are not supported.")
    policy = world_model.policy
    loss, info = TDMPCPolicy.forward(policy, batch)
    stock = loss_fn.orbit.mode == "teacher" and len(loss_fn.orbit.views) == 1
    env = world_model.orbit.counterfactual
    if stock and env is None:
        return loss, info
    coeff = policy.config.consistency_coeff
    world_model.step_cache = {}  # see TDMPCWorldModel.once
    try:
        if not stock:
            orbit_loss, orbit_info = loss_fn(batch)
            canonical = world_model.task_loss(
                world_model.predict(batch, loss_fn.orbit.canonical), world_model.target(batch), batch
            )
            loss = loss + coeff * (orbit_loss - canonical)
            info.update({f"orbit_{k}": v for k, v in orbit_info.items()})
        if env is not None:
            counterfactual = world_model.counterfactual_loss(batch, env)
            loss = loss + coeff * world_model.orbit.counterfactual_weight * counterfactual
            info["orbit_counterfactual"] = float(counterfactual.detach())
    finally:
        world_model.step_cache = None
    return loss, info


def window_view_statistics(dataset_root: Path, repo_id: str, horizon: int, orbit) -> tuple[dict, dict]:
    """Raw per-view statistics of the dataset's horizon windows.

    Each window is written against its first state (`--orbit.rel_anchor=start`), or each of its
    actions against the state of its own step (`step`).
    """
    orbit = tdmpc_orbit(orbit)
    ds = open_dataset(repo_id, dataset_root)
    cols = read_columns(ds, [ACTION, OBS_STATE, "episode_index"])
    last = episode_last_index(cols["episode_index"].reshape(-1))
    anchors = sample_anchors(last, horizon - 1, 50_000, seed=0)
    frames = torch.from_numpy(anchors)[:, None] + torch.arange(horizon)[None]  # (N, H)
    windows = torch.from_numpy(cols[ACTION]).float()[frames]
    states = torch.from_numpy(cols[OBS_STATE]).float()
    state = states[frames[:, 0]]
    if orbit.rel_anchor == "step":  # every step a one-action window with its own state
        windows, state = windows.reshape(-1, 1, windows.shape[-1]), states[frames.reshape(-1)]
    kwargs = {"exclude_dims": orbit.exclude_dims, "action_to_state": orbit.action_to_state}
    if orbit.stored != "abs":
        windows = from_view(windows, state, orbit.stored, **kwargs)
    views = sorted(set(orbit.views) | {"abs", "rel"})
    means, stds = view_statistics(windows, state, views, **kwargs)
    return {v: m.tolist() for v, m in means.items()}, {v: s.tolist() for v, s in stds.items()}


def write_sidecar(
    directory: Path, orbit, view_mean: dict, view_std: dict, view_band: float = VIEW_BAND
) -> None:
    """`orbit_tdmpc.json` beside a TD-MPC checkpoint, written atomically."""
    payload = {"orbit": asdict(orbit), "view_mean": view_mean, "view_std": view_std, "view_band": view_band}
    atomic_write_json(Path(directory) / SIDECAR, payload, sort_keys=False)


def read_sidecar(directory: Path) -> dict | None:
    path = Path(directory) / SIDECAR
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise OrbitInputError(
            f"{path}: not JSON ({e}); train the checkpoint again or delete the file."
        ) from e


def attach(
    policy, orbit, dataset_stats: dict, view_mean: dict, view_std: dict, view_band: float = VIEW_BAND
) -> TDMPCWorldModel:
    """Make `policy.forward` the orbit loss and let its checkpoints carry `orbit_tdmpc.json`.

    Both are instance attributes that are not modules, so `state_dict()`, `config.json` and the
    saved weights stay those of a stock TD-MPC.
    """
    orbit = tdmpc_orbit(orbit)
    orbit.validate()
    if orbit.counterfactual is not None and OBS_ENV_STATE not in dataset_stats:
        raise OrbitInputError(
            f"--orbit.counterfactual={orbit.counterfactual} sets the simulator from {OBS_ENV_STATE}, "
            "which this dataset does not have."
        )
    world_model = TDMPCWorldModel(policy, orbit, dataset_stats, view_mean, view_std, view_band)
    # TD-MPC's d: squared distance (the units of its consistency loss) unless asked otherwise.
    with_d = replace(orbit, disagreement="sq") if orbit.disagreement == "auto" else orbit
    loss_fn = OrbitLoss(world_model, with_d)
    policy.forward = partial(orbit_forward, world_model, loss_fn)
    save = policy._save_pretrained

    def save_with_sidecar(save_directory: Path, **kwargs) -> None:
        save(save_directory, **kwargs)
        write_sidecar(Path(save_directory), orbit, view_mean, view_std, view_band)

    policy._save_pretrained = save_with_sidecar
    return world_model
