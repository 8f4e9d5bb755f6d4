"""`orbit_wm`: a latent world model on a frozen encoder, trained with Eq. (repair), as a LeRobot policy.

The model and its verbs are `lerobot_orbit.models.world_model.OrbitWorldModel` (`self.world`);
what the policy reads from its training data is `data.py`; the planners are
`lerobot_orbit.planning`; what an environment's fixed goal adds to a decision is its adapter's
(`lerobot_orbit.envs`). This class is the LeRobot side: `forward(batch)` is the training entry
(loss + info: each view's task loss, agreement), `select_action(batch)` plans a window every
`planner.n_action_steps` env steps, so `lerobot-eval` runs it as is.
"""

import logging
from collections import deque
from dataclasses import replace
from pathlib import Path

import torch
from lerobot.configs import PreTrainedConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import OBS_STATE
from torch import Tensor

from lerobot_orbit.core.adapters import env_adapter
from lerobot_orbit.core.processor import first_frame_state
from lerobot_orbit.core.views import view_key
from lerobot_orbit.latents.encoders import FrozenEncoder, drawn_frames, make_encoder
from lerobot_orbit.models.frames import KeypointLayout
from lerobot_orbit.models.predictor import OrbitPredictor
from lerobot_orbit.models.world_model import OrbitWorldModel
from lerobot_orbit.planning import PlannerConfig, PlanRequest, make_planner
from lerobot_orbit.planning.control import shift_plan
from lerobot_orbit.planning.planner import window_to_steps
from lerobot_orbit.policies.orbit_wm import data
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint
from lerobot_orbit.policies.orbit_wm.configuration_orbit_wm import OrbitWMConfig
from lerobot_orbit.policies.orbit_wm.statistics import model_views

log = logging.getLogger(__name__)


def with_checkpoint_encoder(config: OrbitWMConfig, checkpoint, revision: str | None = None) -> OrbitWMConfig:
    """`config` with a relative `encoder.name_or_path` that names a folder inside `checkpoint` (a
    local folder, or a hub id whose snapshot holds it) made absolute; otherwise `config` itself."""
    inner = config.encoder.name_or_path
    if not inner or Path(inner).is_absolute():
        return config
    root = Path(checkpoint)
    if not root.is_dir():
        if config.encoder.name != "pose":  # a hub encoder id (facebook/ijepa_vith14_1k), not a folder
            return config
        from huggingface_hub import snapshot_download

        root = Path(snapshot_download(str(checkpoint), revision=revision, allow_patterns=[f"{inner}/*"]))
    if not (root / inner).is_dir():
        return config
    return replace(config, encoder=replace(config.encoder, name_or_path=str((root / inner).resolve())))


class OrbitWMPolicy(PreTrainedPolicy):
    """Latent world model policy; see the module docstring."""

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
        self.cache = data.open_cache(config.latent_cache)
        if self.cache is not None and dataset_meta is not None:
            data.check_cache(self.cache, dataset_meta, self.encoder)
        self.action_dim = config.action_feature.shape[0]
        self.predictor = OrbitPredictor(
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
            frame=KeypointLayout.of(self.encoder) if config.predictor.frame == "block" else None,
            walls=config.predictor.walls,
        )
        self.world = OrbitWorldModel(self.predictor, self._encoder, config)
        self.register_buffer("window_offsets", torch.tensor(config.window_offsets))
        self.register_buffer("goal_latent", torch.zeros(0))  # set by set_goal; empty = fixed goal pose
        # Training windows written relative to their start state, for the planner's data sampler.
        # Planning windows span every hop: hops x window_points targets.
        bank_shape = (config.planner.bank_size, config.hops * config.window_points, self.action_dim)
        self.register_buffer("window_bank", torch.zeros(bank_shape))
        self.register_buffer("window_bank_count", torch.zeros((), dtype=torch.long))
        if dataset_stats is not None:
            stats, bank = data.statistics_and_bank(
                self.world, self.cache, dataset_stats, dataset_meta, bank_shape
            )
            self.predictor.set_statistics(*stats)
            if bank is not None:
                self.window_bank[: len(bank)] = bank
                self.window_bank_count.fill_(len(bank))
        self.teacher = None
        if config.orbit.mode == "orbit_mean":
            self.teacher = [load_orbit_checkpoint(config.orbit.teacher_path, "--policy.orbit.teacher_path")]
        self.reset()

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, *, config: OrbitWMConfig | None = None, **kwargs):
        """LeRobot's loader, with an encoder saved inside the checkpoint folder (a relative
        `encoder.name_or_path`, such as the camera model's `pose_encoder`) read from there, for a
        local folder or a hub id alike."""
        if config is None:
            hub = ("force_download", "token", "cache_dir", "local_files_only", "revision")
            config = PreTrainedConfig.from_pretrained(
                pretrained_name_or_path, **{k: v for k, v in kwargs.items() if k in hub}
            )
        config = with_checkpoint_encoder(config, pretrained_name_or_path, kwargs.get("revision"))
        return super().from_pretrained(pretrained_name_or_path, config=config, **kwargs)

    @property
    def encoder(self) -> FrozenEncoder:
        return self._encoder[0]

    def _apply(self, fn, recurse=True):
        super()._apply(fn, recurse)
        self._encoder[0] = self._encoder[0]._apply(fn)
        return self

    # The model's verbs (`OrbitWorldModel`), as the audit and plan-eval call them on a policy.
    def encode(self, frames: dict[str, Tensor]) -> Tensor:
        return self.world.encode(frames)

    def predict(self, z: Tensor, window: Tensor, view: str) -> Tensor:
        return self.world.predict(z, window, view)

    def rollout(self, z: Tensor, windows: Tensor, view: str) -> Tensor:
        return self.world.rollout(z, windows, view)

    # Training ---------------------------------------------------------------------------------
    def training_latents(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        """Model input at t, embedded z_{t+Delta} and validity (B,), from the cache or the frames."""
        return data.training_latents(self.world, self.cache, batch)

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
        teacher = None if self.teacher is None else self.teacher[0].to(z.device).world
        loss, info = self.world.objective(z[valid], target[valid], windows, teacher)
        info["valid_fraction"] = float(valid.float().mean())
        if self.training and "rel" in orbit.views:
            self.remember_windows(windows[orbit.views.index("rel")])
        return loss, info

    @torch.no_grad()
    def remember_windows(self, windows_rel: Tensor) -> None:
        """Keep the first `planner.bank_size` training windows (rel view) for the data sampler."""
        n = int(self.window_bank_count)
        if windows_rel.shape[1] != self.window_bank.shape[1]:
            return  # multi-hop banks are cut from the dataset (data.statistics_and_bank)
        take = min(self.window_bank.shape[0] - n, windows_rel.shape[0])
        if take > 0:
            self.window_bank[n : n + take] = windows_rel[:take].to(self.window_bank)
            self.window_bank_count += take

    def get_optim_params(self) -> list:
        return list(self.predictor.parameters())

    # Planning ---------------------------------------------------------------------------------
    def reset(self) -> None:
        self._queue: deque[Tensor] = deque()
        self._generators: list[torch.Generator] = []  # one random stream per batch row
        self._fixed_goal: Tensor | None = None
        self._prev_z: Tensor | None = None  # embedded latent of the previous step (velocity)
        self._plan: Tensor | None = None  # last chosen window per batch row (warm start)
        self._executed = self.config.planner.n_action_steps  # env steps of it executed since
        self._t = 0  # env steps since reset
        self.last_plan: dict[str, Tensor] = {}  # predicted cost and state of the last decision
        self.encoder.reset_stream()  # a tracking encoder starts the episode afresh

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
                planner.goal_pose, first_frame_state(batch[OBS_STATE]).cpu(), self.config.encoder.camera_key
            )
            with drawn_frames(self.encoder):  # drawn by the simulator's own camera
                self._fixed_goal = self.encode({k: v.to(self.world.device) for k, v in frames.items()})
        return self._fixed_goal

    def planner_config(self) -> PlannerConfig:
        """The planner settings; the fixed goal pose scores only the dims the encoder names as the
        block's (`BLOCK_DIMS`), since the goal pose says nothing about the agent."""
        cfg = self.config.planner
        block = getattr(self.encoder, "BLOCK_DIMS", None)
        if not self.goal_latent.numel() and block is not None and cfg.goal_dims is None:
            cfg = replace(cfg, goal_dims=list(block))
        return cfg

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

    def row_request(
        self, b: int, z: Tensor, goal: Tensor, state: Tensor, cfg: PlannerConfig, bank
    ) -> PlanRequest:
        """Batch row b's complete `PlanRequest` for the planner `cfg.mode` names."""
        dev = z.device
        request = PlanRequest(
            z.cpu(),
            goal.cpu(),
            state.cpu(),
            self.window_offsets.cpu(),
            self.action_dim,
            self.row_generator(b),
            bank,
        )
        request.predict = lambda zz, ww, v: self.predict(zz.to(dev), ww.to(dev), v).cpu()
        return self.control_request(request, b, cfg) if cfg.mode == "control" else request

    def control_request(self, request: PlanRequest, b: int, cfg: PlannerConfig) -> PlanRequest:
        """The control planner's part of a request: deadline, warm start, outcome and cost, with
        the environment adapter's alignment near a fixed goal pose (`EnvAdapter.align`)."""
        ctl, fixed_goal = cfg.control, not self.goal_latent.numel()
        steps = (int(request.offsets[-1]) + 1) * self.config.hops
        # A goal with a deadline (goal25: 25 steps from the reset) shrinks the horizon as it nears;
        # without one (goal_steps 0) the horizon rolls with the plan.
        remaining = int(min(max(ctl.goal_steps - self._t, 1), steps)) if ctl.goal_steps else steps
        align, adapter = None, env_adapter(cfg.env)
        pixels = self.world.block_pixels(request.z, request.goal) if fixed_goal and adapter.align else None
        if pixels is not None:
            align = adapter.align(*pixels, request.state.numpy(), ctl.align)
        if align is not None and align.steps:
            remaining = min(remaining, align.steps)  # alignment: read the cost close in
        # The cost is read at the deadline: roll out only the hops that reach it (a state predicted
        # past the deadline has the agent settled where the real one is still moving).
        hops = min(self.config.hops, -(-remaining // self.config.window_points))
        every_hop = align is not None and align.every_hop
        rows_outcome, state = self.outcome_rows(cfg.notation), request.state
        return replace(
            request,
            outcome=lambda zz, cands: rows_outcome(
                zz, cands, state.expand(cands.shape[0], -1), hops, every_hop
            ),
            cost=self.world.cost(request.goal, ctl, with_agent=not fixed_goal, align=align),
            steps=steps,
            remaining=remaining,
            hops=hops,
            every_hop=every_hop,
            warm=None if self._plan is None else shift_plan(self._plan[b], self._executed),
            goal_agent=None if fixed_goal else self.world.agent_of(request.goal),
        )

    def outcome_rows(self, notation: str):
        """outcome(z (N, D'), absolute windows (N, T, A), states (N, A), hops, every_hop) ->
        predictions (N, D), with a hops dim before D with `every_hop`; on the model's device,
        answered on the CPU."""
        dev = self.world.device

        def outcome(zz: Tensor, cands: Tensor, anchor: Tensor, hops: int, every_hop: bool = False) -> Tensor:
            return self.world.outcome(
                zz.to(dev), cands.to(dev), anchor.to(dev), notation, hops, every_hop
            ).cpu()

        return outcome

    def plan_rows(self, z: Tensor, goal: Tensor, state: Tensor, cfg: PlannerConfig, bank) -> list[Tensor]:
        """Every batch row's chosen absolute window (T, A). The control planner searches the rows
        side by side, one pass of the model per round for all of them (`control.lockstep`);
        otherwise the rows are planned one after another."""
        requests = [self.row_request(b, z[b], goal[b], state[b], cfg, bank) for b in range(z.shape[0])]
        planner = make_planner(cfg)
        if cfg.mode == "control" and len(requests) > 1 and cfg.control.lockstep:
            outs = planner.plan_rows(requests, self.outcome_rows(cfg.notation))
        else:
            outs = [planner.plan(r) for r in requests]
        # What the last row's decision predicted, for plan-eval's exploitation check.
        last = outs[-1]
        self.last_plan = (
            {"score": last["score"]}
            if cfg.mode == "select"
            else {"cost": last["cost"], "prediction": last["prediction"], "remaining": requests[-1].remaining}
        )
        return [o["window_abs"] for o in outs]

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """Plan one window per batch row; returns absolute per-step targets (B, n_action_steps, A)."""
        cfg = self.planner_config()
        self.check_frame_size(batch)
        z = self.world.observe({k: batch[k] for k in self.encoder.input_keys})
        z_in = self.world.model_input(z, z if self._prev_z is None else self._prev_z)
        state = first_frame_state(batch[OBS_STATE]).float()
        count = int(self.window_bank_count)
        bank = self.window_bank[:count].cpu() if count else None
        control = cfg.mode == "control"
        if control and self.window_offsets[-1] + 1 != len(self.window_offsets):
            raise ValueError("planner mode 'control' needs a dense window (window_points = horizon steps).")
        windows = self.plan_rows(z_in, self.goal_for(batch), state, cfg, bank)
        self._plan, self._executed = torch.stack(windows), cfg.n_action_steps
        offsets = torch.arange(windows[0].shape[0]) if control else self.window_offsets.cpu()
        chunks = [window_to_steps(w, offsets, cfg.n_action_steps) for w in windows]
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
        if self.config.velocity and len(self._queue) == 1:
            # the next step decides, and its velocity starts from this step's latent: only the
            # step before a decision is encoded (a camera encoder's cost, paid once a decision)
            self._prev_z = self.world.observe({k: batch[k] for k in self.encoder.input_keys})
        self._t += 1
        return self._queue.popleft()
