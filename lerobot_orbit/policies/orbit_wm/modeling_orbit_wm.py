"""`orbit_wm`: a latent world model on a frozen encoder, trained with Eq. (repair).

Verbs used by the loss, the metrics and the planner:
- `encode(frames) -> z`: frozen encoder, centred and l2-normalised (the model's latent space);
- `predict(z, window, view) -> z_next`: one hop of Delta;
- `rollout(z, windows, view) -> (B, H, D)`: H hops, feeding each prediction back in.

`forward(batch)` is LeRobot's training entry: loss + info (each view's task loss, agreement).
`select_action(batch)` plans with the planner `planner.mode` names (`lerobot_orbit.planning`), so
`lerobot-eval` runs it as is; the costs are `lerobot_orbit.planning.costs`.
"""

import logging
from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE
from torch import Tensor, nn

from lerobot_orbit.core.loss import orbit_objective
from lerobot_orbit.core.processor import first_frame_state
from lerobot_orbit.core.views import to_view, view_key
from lerobot_orbit.envs import env_adapter
from lerobot_orbit.latents.cache import load_cache
from lerobot_orbit.latents.encoders import FrozenEncoder, make_encoder
from lerobot_orbit.models.frames import KeypointLayout
from lerobot_orbit.models.predictor import OrbitPredictor
from lerobot_orbit.planning import PlanRequest, banks, costs, make_planner
from lerobot_orbit.planning.control import shift_plan
from lerobot_orbit.planning.planner import window_to_steps
from lerobot_orbit.policies.orbit_wm import statistics
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig
from lerobot_orbit.policies.orbit_wm.statistics import model_views

log = logging.getLogger(__name__)


def ensemble_cost(cost, std_weight: float):
    """Per-member cost of predictions (N, K, D) -> mean + `std_weight` x std over the K members.

    A window the members disagree on is one the data did not pin down; the spread penalises it,
    so the search prefers plans every member expects to work.
    """

    def combined(p: Tensor) -> Tensor:
        c = cost(p.flatten(0, 1)).view(p.shape[0], p.shape[1])
        return c.mean(1) + std_weight * c.std(1)

    return combined


def best_over_hops(cost):
    """Cost of predictions (..., H, D) -> the best (lowest) over the H hops (...,): a plan that
    passes through the goal on its way counts as reaching it, as a success test held at every
    step counts it."""

    def best(p: Tensor) -> Tensor:
        return cost(p.flatten(0, -2)).view(p.shape[:-1]).amin(-1)

    return best


class OrbitWMPolicy(PreTrainedPolicy):
    """Latent world model policy; see the module docstring for its verbs."""

    config_class = OrbitWMConfig
    name = "orbit_wm"

    def __init__(
        self,
        config: OrbitWMConfig,
        dataset_stats: dict | None = None,
        encoder: FrozenEncoder | None = None,
        dataset_meta=None,
        **kwargs,
    ):
        super().__init__(config)
        config.validate_features()
        self.config = config
        # The frozen encoder is kept outside the module tree so checkpoints hold only the predictor.
        state_dim = config.robot_state_feature.shape[0]
        self._encoder = [encoder or make_encoder(config.encoder, config.device or "cpu", state_dim)]
        self.cache = self.open_cache(config.latent_cache)
        if self.cache is not None and dataset_meta is not None:
            self.check_cache(dataset_meta)
        self.action_dim = config.action_feature.shape[0]

        def new_predictor() -> OrbitPredictor:
            return OrbitPredictor(
                self.encoder.latent_dim,
                self.action_dim,
                config.window_points,
                model_views(config),
                config.predictor.hidden_dim,
                config.predictor.depth,
                config.predictor.activation,
                space=config.latent_space,
                extra_dim=self.encoder.latent_dim if config.velocity else 0,
                predict_extra=config.velocity,
                view_token=config.view_token,
                dropout=config.predictor.dropout,
                frame=KeypointLayout.of(self.encoder) if config.predictor.frame == "block" else None,
            )

        self.predictor = new_predictor()
        # Further ensemble members (`ensemble` - 1): same data and loss, their own initialisation;
        # their disagreement tells the planner where the model does not know (see plan_row).
        self.members = nn.ModuleList([new_predictor() for _ in range(config.ensemble - 1)])
        self.register_buffer("window_offsets", torch.tensor(config.window_offsets))
        self.register_buffer("goal_latent", torch.zeros(0))  # set by set_goal; empty = fixed goal pose
        # Training windows written relative to their start state, for the planner's data sampler.
        # Planning windows span every hop: hops x window_points targets.
        bank_shape = (config.planner.bank_size, config.hops * config.window_points, self.action_dim)
        self.register_buffer("window_bank", torch.zeros(bank_shape))
        self.register_buffer("window_bank_count", torch.zeros((), dtype=torch.long))
        # What each bank window did, for retrieval (planner.control.retrieve): the block's dims relative
        # to the agent at the window's start and at its end, in pixels (keypoint encoders).
        context_dim = 2 * len(getattr(self.encoder, "BLOCK_DIMS", ()))
        self.register_buffer("window_bank_context", torch.zeros(config.planner.bank_size, context_dim))
        # Recorded states every `subgoals.stride` steps (raw latents, episode ids) for the subgoal search.
        subgoals = config.planner.control.subgoals
        self.register_buffer("subgoal_bank", torch.zeros(subgoals.states, self.encoder.latent_dim))
        self.register_buffer("subgoal_episode", torch.full((subgoals.states,), -1, dtype=torch.long))
        self._register_load_state_dict_pre_hook(self._bank_context_default)
        if dataset_stats is not None:
            stats = self.statistics_from_dataset(dataset_stats, dataset_meta)
            for predictor in self.ensemble:
                predictor.set_statistics(*stats)
        self.teacher = None
        if config.orbit.mode == "orbit_mean":
            from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint

            self.teacher = [load_orbit_checkpoint(config.orbit.teacher_path, "--policy.orbit.teacher_path")]
        self.reset()

    def _bank_context_default(self, state_dict, prefix, *args) -> None:
        """Checkpoints saved before the bank had context load with an empty one (no retrieval)."""
        key = prefix + "window_bank_context"
        if key not in state_dict:
            state_dict[key] = torch.zeros_like(self.window_bank_context)
        for name in ("subgoal_bank", "subgoal_episode"):
            saved = state_dict.get(prefix + name)
            if saved is None:  # saved before the subgoal search existed
                state_dict[prefix + name] = getattr(self, name).clone()
            elif saved.shape != getattr(self, name).shape:
                # The bank is the checkpoint's, whatever --policy.planner.control.subgoals.states says at
                # evaluation (0 there turns the search off without refusing the weights).
                setattr(self, name, torch.empty_like(saved))

    @staticmethod
    def open_cache(path: str | None):
        """The latent cache for training; at inference (another machine, no cache) the encoder is used."""
        if not path:
            return None
        if not (Path(path) / "meta.json").is_file():
            log.warning("latent cache %s not found: latents will be computed by the encoder.", path)
            return None
        return load_cache(path)

    def check_cache(self, dataset_meta) -> None:
        """Refuse a cache built from another dataset or encoder: its indices would mean other frames."""
        from lerobot_orbit.datasets.reading import dataset_fingerprint
        from lerobot_orbit.latents.cache import CacheMismatchError, describe_mismatch

        expected = {"dataset": dataset_fingerprint(dataset_meta), "encoder": self.encoder.fingerprint()}
        if self.cache.fingerprint != expected:
            raise CacheMismatchError(
                f"--policy.latent_cache={self.cache.path} was built for a different input: "
                f"{describe_mismatch(expected, self.cache.fingerprint)}. Build one for this dataset with "
                "lerobot-orbit-encode."
            )

    @property
    def encoder(self) -> FrozenEncoder:
        return self._encoder[0]

    def _apply(self, fn, recurse=True):
        super()._apply(fn, recurse)
        self._encoder[0] = self._encoder[0]._apply(fn)
        return self

    # Statistics -------------------------------------------------------------------------------
    def statistics_from_dataset(self, stats: dict, dataset_meta=None) -> tuple:
        """Latent mean, per-view window mean/std and latent std (`statistics.py`); with the
        dataset's windows at hand, the planner's banks are cut from the same columns."""
        latent_mean, latent_std = statistics.latent_stats(stats, self.encoder, self.config, self.cache)
        if dataset_meta is None or getattr(dataset_meta, "root", None) is None:
            views = statistics.view_stats_from_feature_stats(stats, self.config, self.action_dim)
            return (latent_mean, *views, latent_std)
        with_context = self.pixel_cost and OBS_ENV_STATE in self.encoder.input_keys
        cols, last = statistics.training_columns(dataset_meta, with_context)
        means, stds = statistics.view_stats_from_windows(cols, last, self.config, self.window_offsets.cpu())
        if self.config.hops > 1:
            self.fill_bank(cols, last)
        if self.subgoal_bank.shape[0] and self.pixel_cost:
            self.fill_subgoal_bank(cols)
        return latent_mean, means, stds, latent_std

    def fill_bank(self, cols: dict, last: np.ndarray) -> None:
        """The window bank (and its context, keypoint encoders) cut from the dataset's columns."""
        has_context = self.window_bank_context.shape[1] > 0
        rel, context = banks.cut_window_bank(
            cols,
            last,
            self.window_bank.shape[0],
            self.window_bank.shape[1],
            self.config.orbit,
            self.encoder if has_context else None,
        )
        self.window_bank[: len(rel)] = rel
        self.window_bank_count.fill_(len(rel))
        if context is not None:
            self.window_bank_context[: len(rel)] = context

    def fill_subgoal_bank(self, cols: dict) -> None:
        """The subgoal search's recorded states, cut from the dataset's columns."""
        stride = self.config.planner.control.subgoals.stride
        states, episodes = banks.cut_subgoal_bank(cols, self.subgoal_bank.shape[0], stride, self.encoder)
        self.subgoal_bank[: len(states)] = states
        self.subgoal_episode[: len(states)] = episodes

    def retrieved_bank(self, bank: Tensor, z: Tensor, goal: Tensor, k: int) -> Tensor:
        """The `k` bank windows whose recorded effect is nearest to taking the block from where
        it is now (relative to the agent, from the embedded latent z) to the goal."""
        d, enc = self.encoder.latent_dim, self.encoder
        raw_now = self.predictor.unembed(z[None, :d].cpu())
        raw_goal = self.predictor.unembed(goal[None].cpu())
        want = torch.cat(
            [banks.block_from_agent(enc, raw_now, raw_now), banks.block_from_agent(enc, raw_goal, raw_now)], 1
        )
        return banks.nearest_effect(bank, self.window_bank_context[: len(bank)].cpu(), want, k)

    def block_frame_bank(self, bank: Tensor, z: Tensor, state: Tensor, k: int) -> Tensor:
        """The `k` bank windows carried onto the block of z (D',) that start nearest the agent
        `state` (A,) (`banks.block_frame_windows`), rel to the agent."""
        enc, d = self.encoder, self.encoder.latent_dim
        px = enc.to_pixels(self.predictor.unembed(z[None, :d].cpu()))[0]
        block = px[list(enc.BLOCK_DIMS)].reshape(-1, 2)
        context = self.window_bank_context[: len(bank)].cpu()
        return banks.block_frame_windows(bank, context, block, state.reshape(-1).cpu(), k)

    # Verbs ------------------------------------------------------------------------------------
    @torch.no_grad()
    def encode(self, frames: dict[str, Tensor]) -> Tensor:
        """Frames {key: (B, ...)} -> embedded latents (B, D)."""
        return self.predictor.embed(self.encoder(frames).to(self.predictor.latent_mean.device))

    @property
    def ensemble(self) -> list[OrbitPredictor]:
        """The predictor and the further ensemble members (just the predictor when `ensemble` = 1)."""
        return [self.predictor, *self.members]

    def predict(self, z: Tensor, window: Tensor, view: str, member: int = 0) -> Tensor:
        """One hop: embedded z (B, D), window (B, T, A) written in `view` -> future (B, D)."""
        return self.ensemble[member](z, window, view)

    def rollout(self, z: Tensor, windows: Tensor, view: str) -> Tensor:
        """H hops: z (B, D), windows (B, H, T, A) -> predictions (B, H, D), own output fed back."""
        preds = []
        for h in range(windows.shape[1]):
            z = self.predict(z, windows[:, h], view)
            preds.append(z)
        return torch.stack(preds, dim=1)

    def outcome(
        self,
        z: Tensor,
        windows_abs: Tensor,
        state: Tensor,
        view: str,
        hops: int | None = None,
        member: int = 0,
        every_hop: bool = False,
    ) -> Tensor:
        """Where `hops` (default `config.hops`) hops of targets lead: z (N, D'), windows (N, >= hops*T, A).

        Each hop's window is written in `view` against that hop's own start state: the true
        `state` (N, S) for the first, the agent position read off the prediction for the next
        (`state_of`), as the training windows were written against each sample's own state.
        Returns the final prediction (N, D'), or with `every_hop` each hop's (N, hops, D').
        """
        t, hops = self.config.window_points, hops or self.config.hops
        preds = []
        for h in range(hops):
            chunk = windows_abs[:, h * t : (h + 1) * t]
            z = self.predict(z, to_view(chunk, state, view), view, member)
            preds.append(z)
            if h + 1 < hops:
                state = self.state_of(z)
        return torch.stack(preds, dim=1) if every_hop else z

    def state_of(self, z: Tensor) -> Tensor:
        """The agent state (N, A) a standardised latent (N, D') encodes, in action units: read off
        the keypoints, or off the proprioception dims of a camera encoder with `proprio`."""
        if not self.reads_agent:
            raise ValueError(
                "multi-hop planning reads the agent from the latent: use the keypoint encoder, or a "
                "camera encoder with --policy.encoder.proprio=true, in the standardised latent space."
            )
        d = self.encoder.latent_dim
        return self.encoder.agent_of(self.predictor.unembed(z[..., :d]))

    # Training ---------------------------------------------------------------------------------
    def model_input(self, z: Tensor, z_prev: Tensor | None) -> Tensor:
        """What the predictor reads besides the window: z (B, D), and z - z_prev with `velocity`."""
        return torch.cat([z, z - z_prev], dim=-1) if self.config.velocity else z

    def training_latents(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        """Model input at t (z_t, and its velocity), embedded z_{t+Delta}, validity mask (B,)."""
        h = self.config.horizon_steps
        if self.cache is not None:
            index = batch["index"].long().cpu()
            target, valid = self.cache.future_index(index, h)
            prev = index - (self.cache.frame_index[index] > 0).long()
            dev = self.predictor.latent_mean.device
            rows = self.cache.rows(torch.cat([index, prev, target, target - 1])).to(dev)  # one read
            z, z_prev, nxt, nxt_prev = self.predictor.embed(rows).chunk(4)
            return self.model_input(z, z_prev), self.model_input(nxt, nxt_prev), valid.to(dev)
        # Frames per sample are t, t + Delta[, t - 1, t + Delta - 1] (observation_delta_indices).
        keys = self.encoder.input_keys
        frames = [self.encode({k: batch[k][:, i] for k in keys}) for i in range(batch[keys[0]].shape[1])]
        pad = batch.get(f"{keys[0]}_is_pad")
        now = frames[0]
        valid = torch.ones(now.shape[0], dtype=torch.bool, device=now.device) if pad is None else ~pad[:, 1]
        if self.config.velocity:
            return self.model_input(now, frames[2]), self.model_input(frames[1], frames[3]), valid
        return now, frames[1], valid

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        orbit = self.config.orbit
        missing = [view_key(v) for v in orbit.views if view_key(v) not in batch]
        if missing:
            raise KeyError(
                f"batch lacks {missing}: run the orbit_action_views processor step "
                "(make_orbit_wm_pre_post_processors adds it)."
            )
        z, target, valid = self.training_latents(batch)
        if not valid.any():
            raise ValueError("no sample in this batch has a future frame Delta ahead inside its episode.")
        windows = torch.stack([batch[view_key(v)][valid] for v in orbit.views])
        z, target = z[valid], target[valid]
        teacher_predict = None
        if self.teacher is not None:
            teacher = self.teacher[0].to(z.device)
            teacher_predict = lambda v: teacher.predict(z, windows[orbit.views.index(v)], v)  # noqa: E731
        losses, infos = [], []
        for predictor in self.ensemble:  # each member: the same objective, own weights
            preds = dict(zip(orbit.views, predictor.forward_views(z, windows, orbit.views), strict=True))
            loss_k, info_k = orbit_objective(
                preds.__getitem__,
                target,
                orbit.views,
                orbit.canonical,
                orbit.mode,
                orbit.lambda_,
                self.task_loss(),
                orbit.temperature,
                teacher_predict,
                None if orbit.disagreement == "auto" else orbit.disagreement,
            )
            losses.append(loss_k)
            infos.append(info_k)
        loss, info = torch.stack(losses).mean(), infos[0]  # logged figures are the first member's
        info["valid_fraction"] = float(valid.float().mean())
        if self.training and "rel" in orbit.views:
            self.remember_windows(windows[orbit.views.index("rel")])
        return loss, info

    def task_loss(self):
        """The orbit task loss: `orbit.task`, or with `balance_proprio` an mse whose camera and
        robot-state dims weigh half each (the velocity dims alike)."""
        orbit = self.config.orbit
        if not (self.config.balance_proprio and orbit.task == "mse" and hasattr(self.encoder, "visual_dim")):
            return orbit.task
        d, visual = self.encoder.latent_dim, self.encoder.visual_dim
        one = torch.cat([torch.full((visual,), 0.5 / visual), torch.full((d - visual,), 0.5 / (d - visual))])
        weight = (one.repeat(2 if self.config.velocity else 1) * d).to(self.predictor.latent_mean.device)

        def balanced_mse(pred: Tensor, target: Tensor) -> Tensor:
            return (weight * (pred - target).pow(2)).mean()

        return balanced_mse

    @torch.no_grad()
    def remember_windows(self, windows_rel: Tensor) -> None:
        """Keep the first `planner.bank_size` training windows (rel view) for the data sampler."""
        n = int(self.window_bank_count)
        if windows_rel.shape[1] != self.window_bank.shape[1]:
            return  # multi-hop banks are cut from the dataset (fill_bank)
        take = min(self.window_bank.shape[0] - n, windows_rel.shape[0])
        if take > 0:
            self.window_bank[n : n + take] = windows_rel[:take].to(self.window_bank)
            self.window_bank_count += take

    def get_optim_params(self) -> dict:
        return [p for predictor in self.ensemble for p in predictor.parameters()]

    # Planning ---------------------------------------------------------------------------------
    def reset(self) -> None:
        self._queue: deque[Tensor] = deque()
        self._generators: list[torch.Generator] = []  # one random stream per batch row
        self._fixed_goal: Tensor | None = None
        self._prev_z: Tensor | None = None  # embedded latent of the previous step (velocity)
        self._plan: Tensor | None = None  # last chosen window per batch row (warm start)
        self._executed = self.config.planner.n_action_steps  # env steps of it executed since
        self._near = False  # whether some row's block is near the fixed goal (alignment)
        self._t = 0  # env steps since reset
        self._subgoal_graph = None  # the state graph and distances to the goal, once per episode
        self.last_subgoal: Tensor | None = None
        self.last_plan: dict[str, Tensor] = {}  # predicted cost and state of the last decision

    def set_goal(self, goal_frames: dict[str, Tensor] | None) -> None:
        """Fix the goal from goal observation frames {key: (1, ...)}; None returns to the goal pose."""
        self.goal_latent = torch.zeros(0) if goal_frames is None else self.encode(goal_frames)[0]

    def goal_for(self, batch: dict[str, Tensor]) -> Tensor:
        """The goal latent: the one given to `set_goal`, else the environment adapter's fixed goal
        (`planner.env`, `planner.goal_pose`; PushT: the block's pose), built once per episode in
        the simulator with the agent where it is at the first decision."""
        n = batch[OBS_STATE].shape[0]
        if self.goal_latent.numel():
            return self.goal_latent.expand(n, -1)
        if self._fixed_goal is None or self._fixed_goal.shape[0] != n:
            planner = self.config.planner
            frames = env_adapter(planner.env).goal_frames(
                planner.goal_pose,
                first_frame_state(batch[OBS_STATE]).cpu(),
                self.config.encoder.camera_key,
            )
            self._fixed_goal = self.encode(
                {k: v.to(self.predictor.latent_mean.device) for k, v in frames.items()}
            )
        return self._fixed_goal

    def planner_config(self):
        """The planner settings; the fixed goal pose scores only the dims the encoder names as the
        block's (`BLOCK_DIMS`), since the goal pose says nothing about the agent."""
        cfg = self.config.planner
        block = getattr(self.encoder, "BLOCK_DIMS", None)
        if not self.goal_latent.numel() and block is not None and cfg.goal_dims is None:
            cfg = replace(cfg, goal_dims=list(block))
        return cfg

    def cost_fn(
        self, goal: Tensor, with_agent: bool | None = None, near: bool = False, push: Tensor | None = None
    ):
        """The control planner's cost for one goal (D,), in the encoder's terms
        (`lerobot_orbit.planning.costs`): keypoints in pixels, a camera latent with the agent
        from observation.state, or squared distance in the model's latent space.

        `with_agent`: whether the goal says where the agent ends (default: a goal given to
        `set_goal` does, PushT's fixed goal pose does not; a subgoal, a recorded state, does).
        `near`: the block is within `subgoals.reach_px` of a fixed goal (alignment: the coverage
        term `subgoals.align_coverage` applies). `push` (2,), pixels: the push point the
        alignment pulls the agent to (`subgoals.align_push_weight`), in place of the block's centre.
        """
        cfg, enc, unembed = self.config.planner.control, self.encoder, self.predictor.unembed
        with_agent = bool(self.goal_latent.numel()) if with_agent is None else with_agent
        weight = cfg.agent_weight if with_agent else 0.0
        if self.pixel_cost:
            approach = 0.0 if with_agent else cfg.approach_weight
            cover = cfg.subgoals.align_coverage if near and not with_agent else 0.0
            if push is not None and near and not with_agent:
                approach = cfg.subgoals.align_push_weight
            return costs.keypoint_cost(enc, unembed, goal, weight, approach, cover, push)
        if self.reads_agent:
            return costs.latent_cost(enc, unembed, goal, cfg.latent_weight, weight)
        return costs.squared_distance(goal)

    @property
    def pixel_cost(self) -> bool:
        """Whether predictions map back to pixels (standardised keypoint latent)."""
        return self.config.latent_space == "standardised" and hasattr(self.encoder, "to_pixels")

    @property
    def reads_agent(self) -> bool:
        """Whether the agent's position can be read off a prediction (keypoints, or proprioception)."""
        return self.config.latent_space == "standardised" and hasattr(self.encoder, "agent_of")

    def goal_agent(self, goal: Tensor) -> Tensor | None:
        """Where the agent must end, in action units, when the encoder can say and the goal does."""
        if self.reads_agent and self.goal_latent.numel():
            return self.encoder.agent_of(self.predictor.unembed(goal))
        return None

    def row_generator(self, b: int) -> torch.Generator:
        """Batch row b's own random stream, seeded `planner.seed + b` at reset (row 0's is the one
        a batch of one uses), so a row's decisions do not depend on the rows beside it."""
        while len(self._generators) <= b:
            self._generators.append(
                torch.Generator().manual_seed(self.config.planner.seed + len(self._generators))
            )
        return self._generators[b]

    def use_row_stream(self, b: int) -> None:
        """Plan a batch of one, until the next reset, with the random stream of row b of a batch
        (plan-eval's `--batch_size`: an episode decided as lerobot-eval's vector env decides it)."""
        self._generators = [torch.Generator().manual_seed(self.config.planner.seed + b)]

    def row_request(self, b: int, z: Tensor, goal: Tensor, state: Tensor, cfg, bank) -> PlanRequest:
        """One batch row's `PlanRequest`, with the parts the planner `cfg.mode` reads."""
        dev, offsets = z.device, self.window_offsets.cpu()
        request = PlanRequest(
            z.cpu(), goal.cpu(), state.cpu(), offsets, self.action_dim, self.row_generator(b), bank
        )
        request.predict = lambda zz, ww, v: self.predict(zz.to(dev), ww.to(dev), v).cpu()
        if cfg.mode == "control":
            self.control_request(request, b, cfg)
        return request

    def remember(self, request: PlanRequest, out: dict[str, Tensor], cfg) -> None:
        """What the last decision predicted (`last_plan`), for plan-eval's exploitation check."""
        if cfg.mode == "select":
            self.last_plan = {"score": out["score"]}
        else:
            self.last_plan = {
                "cost": out["cost"],
                "prediction": out["prediction"],
                "remaining": request.remaining,
            }

    def plan_row(self, b: int, z: Tensor, goal: Tensor, state: Tensor, cfg, bank) -> Tensor:
        """One batch row's decision: one `PlanRequest`, one call to the planner `cfg.mode` names;
        returns the chosen absolute window (T, A)."""
        request = self.row_request(b, z, goal, state, cfg, bank)
        out = make_planner(cfg).plan(request)
        self.remember(request, out, cfg)
        return out["window_abs"]

    def plan_rows(self, z: Tensor, goal: Tensor, state: Tensor, cfg, bank) -> list[Tensor]:
        """Every batch row's chosen window (T, A). The control planner searches the rows side by
        side, one pass of the model per round for all of them (`control.lockstep`); otherwise the
        rows are planned one after another."""
        n = z.shape[0]
        if cfg.mode != "control" or n == 1 or not cfg.control.lockstep:
            return [self.plan_row(b, z[b], goal[b], state[b], cfg, bank) for b in range(n)]
        requests = [self.row_request(b, z[b], goal[b], state[b], cfg, bank) for b in range(n)]
        outs = make_planner(cfg).plan_rows(requests, self.outcome_rows(cfg.notation))
        self.remember(requests[-1], outs[-1], cfg)
        return [o["window_abs"] for o in outs]

    def outcome_rows(self, notation: str):
        """outcome(z (N, D'), absolute windows (N, T, A), states (N, A), hops, every_hop) ->
        predictions: (N, D), (N, members, D) with an ensemble, and a hops dim before D with
        `every_hop`; on the model's device, answered on the CPU."""
        dev, members = self.predictor.latent_mean.device, len(self.ensemble)

        def outcome(zz: Tensor, cands: Tensor, anchor: Tensor, hops: int, every_hop: bool = False) -> Tensor:
            zz, cands, anchor = zz.to(dev), cands.to(dev), anchor.to(dev)
            preds = [self.outcome(zz, cands, anchor, notation, hops, k, every_hop) for k in range(members)]
            return (preds[0] if members == 1 else torch.stack(preds, dim=1)).cpu()

        return outcome

    def control_request(self, request: PlanRequest, b: int, cfg) -> None:
        """The control planner's part of a request: deadline, warm start, outcome and cost."""
        state, notation = request.state, cfg.notation
        ctl = cfg.control
        steps = (int(request.offsets[-1]) + 1) * self.config.hops
        # A goal with a deadline (goal25: 25 steps from the reset) shrinks the horizon as it nears;
        # without one (goal_steps 0) the horizon rolls with the plan.
        remaining = int(min(max(ctl.goal_steps - self._t, 1), steps)) if ctl.goal_steps else steps
        align = ctl.subgoals.align_steps
        near = (
            not self.goal_latent.numel()
            and self.block_to_goal_px(request.z, request.goal) < ctl.subgoals.reach_px
        )
        self._near = self._near or near
        if align and near:
            remaining = min(remaining, align)  # alignment: read the cost close in
        if near and ctl.subgoals.align_refine_std:
            request.refine_std = ctl.subgoals.align_refine_std
        # The cost is read at the deadline: roll out only the hops that reach it (a state predicted
        # past the deadline has the agent settled where the real one is still moving).
        hops = min(self.config.hops, -(-remaining // self.config.window_points))
        members = len(self.ensemble)
        subgoal = None if self.goal_latent.numel() else self.subgoal(request.z, request.goal, steps)
        if subgoal is not None:
            request.goal = subgoal
        bank = request.bank_rel
        has_context = bank is not None and bool(self.window_bank_context.abs().sum())
        if ctl.retrieve and has_context:
            request.bank_rel = self.retrieved_bank(bank, request.z, request.goal, ctl.retrieve)
        if near and ctl.block_frame and has_context:
            request.bank_rel = self.block_frame_bank(bank, request.z, state, ctl.block_frame)

        rows_outcome = self.outcome_rows(notation)
        every_hop = near and subgoal is None and ctl.subgoals.align_every_hop

        def outcome(zz: Tensor, cands: Tensor) -> Tensor:
            return rows_outcome(zz, cands, state.expand(cands.shape[0], -1), hops, every_hop)

        push = self.push_point(request.z, request.goal) if near and ctl.subgoals.align_push_weight else None
        cost = self.cost_fn(
            request.goal, with_agent=True if subgoal is not None else None, near=near, push=push
        )
        cost = best_over_hops(cost) if every_hop else cost
        request.outcome = outcome
        request.cost = cost if members == 1 else ensemble_cost(cost, ctl.ensemble_std)
        request.steps, request.remaining, request.hops = steps, remaining, hops
        request.every_hop = every_hop
        request.warm = None if self._plan is None else shift_plan(self._plan[b], self._executed)
        request.goal_agent = self.goal_agent(request.goal)
        if subgoal is not None:
            request.goal_agent = self.encoder.agent_of(self.predictor.unembed(subgoal))
        if near and subgoal is None and ctl.subgoals.align_contact_reach:
            request.adjust = self.contact_gate(
                request.z, request.goal, state, hops, ctl.subgoals.align_contact_reach, every_hop
            )
        if near and ctl.subgoals.align_push_windows:
            request.extra = self.push_windows(
                request.z, request.goal, state, steps, ctl.subgoals.align_push_windows, request.generator
            )
        self.last_subgoal = subgoal

    def contact_gate(self, z: Tensor, goal: Tensor, state: Tensor, hops: int, reach: float, every_hop: bool):
        """`PlanRequest.adjust` for the fixed goal's alignment (`subgoals.align_contact_reach`):
        every hop a candidate ends before its targets first come within `reach` pixels of the
        block in z (D',) keeps the block where it is now; None without the adapter's `first_reach`.
        Predictions are those `outcome_rows` answers: (N, [members,] [hops with `every_hop`,] D)."""
        adapter = env_adapter(self.config.planner.env)
        if adapter.first_reach is None or not self.pixel_cost:
            return None
        block_px, _ = self.block_pixels(z, goal)
        agent = state.cpu().numpy()
        dims = list(self.encoder.BLOCK_DIMS)
        now = z[dims]
        ends = torch.arange(1, hops + 1) * self.config.window_points - 1  # the env step each hop ends on
        members = len(self.ensemble)

        def adjust(pred: Tensor, cands: Tensor) -> Tensor:
            first = adapter.first_reach(block_px, agent, cands, reach)  # (N,)
            still = (
                first[:, None] > (ends if every_hop else ends[-1:])[None]
            )  # the block cannot have moved yet
            still = still if every_hop else still[:, 0]
            still = still.unsqueeze(1) if members > 1 else still
            out = pred.clone()
            out[..., dims] = torch.where(still[..., None], now.to(pred.dtype), pred[..., dims])
            return out

        return adjust

    def block_pixels(self, z: Tensor, goal: Tensor) -> tuple[np.ndarray, np.ndarray]:
        """The block's keypoints in z (D',) and in the goal (D,), in pixels (K * 2,) each."""
        enc, dev, block = self.encoder, self.predictor.latent_mean.device, list(self.encoder.BLOCK_DIMS)
        both = torch.stack([z[: enc.latent_dim], goal[: enc.latent_dim]]).to(dev)
        px = enc.to_pixels(self.predictor.unembed(both))[:, block].double().cpu().numpy()
        return px[0], px[1]

    def push_point(self, z: Tensor, goal: Tensor) -> Tensor | None:
        """Where the agent stands to push the block in z (D',) towards the goal's pose, in pixels
        (2,): the environment adapter's `push_point`; None when it has none or the encoder has no
        block keypoints."""
        adapter = env_adapter(self.config.planner.env)
        if adapter.push_point is None or not self.pixel_cost:
            return None
        return torch.as_tensor(adapter.push_point(*self.block_pixels(z, goal)), dtype=torch.float32)

    def push_windows(
        self, z: Tensor, goal: Tensor, state: Tensor, steps: int, n: int, generator
    ) -> Tensor | None:
        """`n` absolute windows (n, steps, A) of the data's pose pushes towards the goal's pose from
        where the block in z (D',) and the agent `state` (A,) are: the environment adapter's
        `push_windows`, drawn from a seed the row's `generator` gives; None without one."""
        adapter = env_adapter(self.config.planner.env)
        if adapter.push_windows is None or not self.pixel_cost:
            return None
        rng = np.random.default_rng(int(torch.randint(0, 2**31 - 1, (1,), generator=generator)))
        block, goal_block = self.block_pixels(z, goal)
        windows = adapter.push_windows(block, goal_block, state.double().numpy(), steps, n, rng)
        return torch.as_tensor(windows, dtype=torch.float32)

    def block_to_goal_px(self, z: Tensor, goal: Tensor) -> float:
        """Mean keypoint distance (pixels) of the block in z (D',) from the goal's; inf when the
        encoder has no block keypoints."""
        if not self.pixel_cost:
            return float("inf")
        block, goal_block = self.block_pixels(z, goal)
        return float(np.linalg.norm((block - goal_block).reshape(-1, 2), axis=1).mean())

    def subgoal(self, z: Tensor, goal: Tensor, horizon: int) -> Tensor | None:
        """The recorded state (embedded, (D,)) to aim at next on the way to the fixed goal `goal`;
        None when subgoals are off, the block is within `reach_px` of the goal, or no chain of
        recorded states leads there (the planner then plans at the goal itself).

        The state graph and every state's distance to the goal are computed once per episode
        (`subgoals.distances_to`); a decision then finds the best entry state and walks the chain
        to the first state at least `horizon` env steps along it.
        """
        from lerobot_orbit.planning.subgoals import (
            UnreachableGoalError,
            block_distance,
            chain_from,
            distances_to,
            state_graph,
        )

        sg, enc = self.config.planner.control.subgoals, self.encoder
        n = int((self.subgoal_episode >= 0).sum())
        if not n or not sg.states or not self.pixel_cost:  # states=0 at plan time turns them off
            return None
        dev, d = self.predictor.latent_mean.device, enc.latent_dim

        def unembed(x: Tensor) -> Tensor:
            return self.predictor.unembed(x.to(dev)).cpu()

        block_dims, agent_dims = list(enc.BLOCK_DIMS), list(enc.AGENT_DIMS)
        raw = self.subgoal_bank[:n].cpu()
        px = enc.to_pixels(raw)
        block, agent = px[:, block_dims].reshape(n, -1, 2), px[:, agent_dims]
        now = enc.to_pixels(unembed(z[None, :d]))
        now_block, now_agent = now[:, block_dims].reshape(1, -1, 2), now[0, agent_dims]
        goal_block = enc.to_pixels(unembed(goal[None]))[:, block_dims].reshape(1, -1, 2)
        if float(block_distance(now_block, goal_block)) < sg.reach_px:
            return None
        if self._subgoal_graph is None:
            episode = self.subgoal_episode[:n].cpu()
            edges = state_graph(block, agent, episode, sg.stride, sg.link_px, sg.agent_speed)
            targets = block_distance(block, goal_block)[:, 0] < sg.reach_px
            self._subgoal_graph = (edges, *distances_to(edges, targets))
        edges, dist, next_hop = self._subgoal_graph
        near = block_distance(block, now_block)[:, 0] < sg.link_px
        walk = (agent - now_agent).norm(dim=-1) / sg.agent_speed + 1.0
        source = torch.where(near, walk, torch.tensor(float("inf")))
        try:
            chain, _ = chain_from(dist, next_hop, source)
        except UnreachableGoalError:
            return None
        spent, pick = float(source[chain[0]]), chain[-1]
        for a, b in zip(chain, chain[1:], strict=False):
            if spent >= horizon:
                pick = a
                break
            spent += float(edges[a, b])
        return self.predictor.embed(raw[pick][None].to(dev)).cpu()[0]

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """Plan one window per batch row; returns absolute per-step targets (B, n_action_steps, A),
        or fewer steps while aligning a block near the fixed goal (`subgoals.align_action_steps`)."""
        cfg = self.planner_config()
        self.check_frame_size(batch)
        z = self.encode({k: batch[k] for k in self.encoder.input_keys})
        z_in = self.model_input(z, z if self._prev_z is None else self._prev_z)
        goal = self.goal_for(batch)
        state = first_frame_state(batch[OBS_STATE]).float()
        bank = self.window_bank[: int(self.window_bank_count)].cpu() if int(self.window_bank_count) else None
        control = cfg.mode == "control"
        if control and self.window_offsets[-1] + 1 != len(self.window_offsets):
            raise ValueError("planner mode 'control' needs a dense window (window_points = horizon steps).")
        self._near = False
        windows = self.plan_rows(z_in, goal, state, cfg, bank)
        self._plan = torch.stack(windows)
        offsets = torch.arange(windows[0].shape[0]) if control else self.window_offsets.cpu()
        steps = cfg.n_action_steps
        if control and self._near and cfg.control.subgoals.align_action_steps:
            steps = min(steps, cfg.control.subgoals.align_action_steps)  # replan sooner close in
        self._executed = steps
        chunks = [window_to_steps(w, offsets, steps) for w in windows]
        return torch.stack(chunks).to(state.device)

    def check_frame_size(self, batch: dict[str, Tensor]) -> None:
        """Warn once when the camera's frames are not the size the model was trained on: the
        encoder resizes them, but a frame rendered at another size is not the same picture."""
        key = self.config.encoder.camera_key
        feature = self.config.input_features.get(key)
        if getattr(self, "_size_checked", False) or key not in batch or feature is None:
            return
        self._size_checked = True
        got, want = tuple(batch[key].shape[-2:]), tuple(feature.shape[-2:])
        if got != want:
            log.warning(
                "%s frames are %s, the model was trained on %s frames: in lerobot-eval pass "
                "--env.observation_height=%d --env.observation_width=%d.",
                key,
                "x".join(map(str, got)),
                "x".join(map(str, want)),
                want[0],
                want[1],
            )

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """Receding horizon: replan every `planner.n_action_steps` env steps."""
        if not self._queue:
            self._queue.extend(self.predict_action_chunk(batch).transpose(0, 1))
        if self.config.velocity:  # the velocity at the next decision needs this step's latent
            self._prev_z = self.encode({k: batch[k] for k in self.encoder.input_keys})
        self._t += 1
        return self._queue.popleft()
