"""Control from simulator state, each headline one command (docs/control.md):

- `fixed_goal`: gym-pusht's own task in stock `lerobot-eval`: two state-only collections (scripted
  pushes and wanders; pose pushes towards target poses), merged with LeRobot's `merge_datasets`,
  the control preset trained on them as each of `--models` (λ=16 and the teacher by default,
  `lambda_<x>` for another λ), a decaying tail, `eval_episodes` of stock `lerobot-eval` in both
  notations with bootstrap intervals and the paired `rel` - `abs` difference, and goal25 on a
  held-out collection; with `pixels` (the default) the same models from camera frames: a pose
  encoder trained on a third state-only collection (its frames drawn), each model made to read
  the camera through it (`policies/orbit_wm/camera.py`, render-and-compare refinement on), stock
  `lerobot-eval --env.obs_type=pixels_agent_pos` on the same episodes, paired with the state rows
  (docs/pixels.md);
- `goal25`: DINO-WM's goal25 on one scripted collection, teacher and λ=16.

Every stage is a CLI a user would run (`Stages`: skipped once done, refused when its settings
changed, timed); `results.json` and `report.md` are written under `--out`.
"""

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import yaml
from lerobot.datasets.dataset_tools import merge_datasets
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_orbit.audit.experiments import parse_model
from lerobot_orbit.bench import stock_eval
from lerobot_orbit.bench.stages import BIN, Stages, cli, write_report

REPO = Path(__file__).resolve().parents[2]
PRESET = REPO / "configs" / "train_control_pusht.yaml"
GOAL25 = REPO / "configs" / "plan_eval_goal25.yaml"
PRESET_LAMBDA = float(yaml.safe_load(PRESET.read_text())["policy"]["orbit"]["lambda_"])


def orbit_flags(name: str) -> list[str]:
    """A model name's `--policy.orbit` flags: `teacher`, or `lambda_<x>` (Eq. (repair) at λ = x,
    `lambda_0` pooled). The preset's λ is not written out, so its runs resume under their settings."""
    mode, lam = parse_model(name)
    if mode == "orbit_mean":
        raise ValueError(
            "--models: orbit_mean needs a teacher checkpoint; the control benchmarks train none."
        )
    flags = [f"--policy.orbit.mode={mode}"]
    return flags if mode == "teacher" or lam == PRESET_LAMBDA else [*flags, f"--policy.orbit.lambda_={lam:g}"]


@dataclass
class StateControlConfig:
    """`lerobot-orbit-bench fixed_goal --out=...`: the budget of the fixed-goal headline."""

    out: str = "outputs/headline/fixed_goal"
    # State-only training episodes per collection; fixed_goal merges two collections.
    episodes: int = 10000
    scripted_seed: int = 1
    pose_seed: int = 4
    # Training steps of the control preset, then of the decaying tail (0: no tail).
    steps: int = 40000
    tail_steps: int = 20000
    batch_size: int = 512
    # Models: teacher (at the same budget: its rel collapse) or lambda_<x> (lambda_0: pooled);
    # lambda_1 is the preset's, the shipped state model.
    models: list[str] = field(default_factory=lambda: ["lambda_1", "teacher"])
    # Extra --policy.FIELD=VALUE flags for every training (e.g. predictor.hidden_dim=64).
    policy: list[str] = field(default_factory=list)
    # Extra --policy.planner.FIELD=VALUE flags for every stock lerobot-eval, the checkpoint's
    # planner settings otherwise (e.g. n_action_steps=5: replan every 5 env steps, not the preset's 3).
    planner: list[str] = field(default_factory=list)
    # Stock lerobot-eval on the fixed goal: episodes, rows a batch, env seed, steps an episode.
    eval_episodes: int = 500
    eval_batch_size: int = 50
    eval_seed: int = 0
    eval_steps: int = 300
    # goal25: held-out state-only episodes (collect seed 2, never trained on) and pairs per draw.
    goal25_episodes: int = 300
    goal25_pairs: int = 50
    # From camera frames (fixed_goal): the pose encoder's collection (the pose-push mix), its
    # training steps and batch, and whether its reading is refined by render and compare.
    pixels: bool = True
    pose_episodes: int = 1000
    pose_data_seed: int = 7
    pose_steps: int = 1500
    pose_batch_size: int = 64
    refine: bool = True

    def validate(self) -> None:
        if not self.models:
            raise ValueError("--models takes teacher or lambda_<number> names, got none.")
        for name in self.models:
            orbit_flags(name)
        if min(self.episodes, self.steps, self.eval_episodes, self.eval_batch_size, self.goal25_pairs) < 1:
            raise ValueError(
                "--episodes, --steps, --eval_episodes, --eval_batch_size, --goal25_pairs must be >= 1."
            )


@dataclass
class Goal25StateConfig(StateControlConfig):
    """`lerobot-orbit-bench goal25 --out=...`: goal25 from state, the table of docs/control.md
    (10,000 scripted episodes of collect seed 21, 40,000 steps, no tail)."""

    out: str = "outputs/headline/goal25"
    scripted_seed: int = 21
    tail_steps: int = 0


def collect(stages: Stages, name: str, root: Path, n: int, seed: int, *behaviour: str) -> None:
    flags = [f"--repo_id=local/{name}", f"--root={root}", f"--num_episodes={n}", f"--seed={seed}"]
    stages.run(
        f"collect_{name}", cli("lerobot-orbit-collect", *flags, "--frames=false", *behaviour), root / "meta"
    )


def merge(stages: Stages, parts: dict[str, Path], name: str, root: Path) -> None:
    """LeRobot's own `merge_datasets`, as a stage."""

    def run(_log) -> None:
        sets = [LeRobotDataset(repo, root=path) for repo, path in parts.items()]
        merge_datasets(sets, output_repo_id=f"local/{name}", output_dir=root)

    settings = {"merge_datasets": {k: str(v) for k, v in parts.items()}, "output": str(root)}
    stages.step(f"merge_{name}", settings, root / "meta" / "info.json", run)


def train(stages: Stages, cfg: StateControlConfig, data: Path, name: str) -> Path:
    """The control preset as model `name` (`orbit_flags`), then its decaying tail; the last checkpoint."""
    dataset = [f"--dataset.repo_id=local/{data.name}", f"--dataset.root={data}"]
    common = [*dataset, f"--batch_size={cfg.batch_size}", *[f"--policy.{p}" for p in cfg.policy]]
    run = Path(cfg.out) / "train" / name
    ckpt = run / "checkpoints" / "last" / "pretrained_model"
    flags = [f"--config_path={PRESET}", *common, f"--output_dir={run}", f"--steps={cfg.steps}"]
    flags += [f"--save_freq={cfg.steps}", *orbit_flags(name)]
    stages.run(f"train_{name}", cli("lerobot-orbit-train", *flags), ckpt / "model.safetensors")
    if not cfg.tail_steps:
        return ckpt
    tail = run.with_name(f"{name}_tail")
    flags = [f"--config_path={PRESET}", f"--policy.path={ckpt}", *common, f"--output_dir={tail}"]
    flags += [f"--steps={cfg.tail_steps}", f"--save_freq={cfg.tail_steps}"]
    flags += [f"--policy.optimizer_decay_steps={cfg.tail_steps}", "--policy.optimizer_lr_final=0.00001"]
    last = tail / "checkpoints" / "last" / "pretrained_model"
    stages.run(f"tail_{name}", cli("lerobot-orbit-train", *flags), last / "model.safetensors")
    return last


def stock(
    stages: Stages, cfg: StateControlConfig, name: str, ckpt: Path, notation: str, pixels: bool = False
) -> Path:
    """Stock `lerobot-eval` on the fixed goal, from state or from 96 px frames; its eval_info.json."""
    out = Path(cfg.out) / "lerobot_eval" / f"{name}_{notation}"
    flags = [f"--policy.path={ckpt}", "--env.type=pusht"]
    if pixels:
        flags += [
            "--env.obs_type=pixels_agent_pos",
            "--env.observation_height=96",
            "--env.observation_width=96",
        ]
    else:
        flags.append("--env.obs_type=environment_state_agent_pos")
    flags += [f"--eval.n_episodes={cfg.eval_episodes}", f"--eval.batch_size={cfg.eval_batch_size}"]
    flags += ["--eval.use_async_envs=false", "--policy.device=cpu", f"--seed={cfg.eval_seed}"]
    flags += [f"--env.episode_length={cfg.eval_steps}", f"--policy.planner.notation={notation}"]
    flags += [f"--policy.planner.{p}" for p in cfg.planner]
    stages.run(f"lerobot_eval_{name}_{notation}", cli("lerobot-eval", *flags, f"--output_dir={out}"), out)
    return out / "eval_info.json"


def goal25(stages: Stages, cfg: StateControlConfig, ckpts: dict[str, Path], held_out: Path) -> dict:
    """goal25 on the held-out collection, two draws of pairs (plan-eval seeds 0 and 1)."""
    out = {}
    for seed in (0, 1):
        folder = Path(cfg.out) / f"goal25_seed{seed}"
        flags = [f"--config_path={GOAL25}", f"--dataset.repo_id=local/{held_out.name}"]
        flags += [f"--dataset.root={held_out}", f"--output_dir={folder}", f"--episodes={cfg.goal25_pairs}"]
        flags += [f"--seed={seed}", *[f"--checkpoints.{n}={p}" for n, p in ckpts.items()]]
        stages.run(f"goal25_seed{seed}", cli("lerobot-orbit-plan-eval", *flags), folder / "results.json")
        out[f"seed{seed}"] = json.loads((folder / "results.json").read_text())["goal25"]
    return out


POSE_MIX = ["--wander_prob=0.25", "--pose_push_prob=0.45", "--near_start_prob=0.4", "--goal_pose_share=0.25"]


def pose_encoder(stages: Stages, cfg: StateControlConfig) -> Path:
    """The pose encoder on its own state-only collection (frames drawn from the recorded states)."""
    data = Path(cfg.out) / "data" / "pusht_pose_encoder"
    collect(stages, data.name, data, cfg.pose_episodes, cfg.pose_data_seed, *POSE_MIX)
    folder = Path(cfg.out) / "pose_encoder"
    flags = [f"--dataset.repo_id=local/{data.name}", f"--dataset.root={data}", "--train.objective=pose"]
    flags += [f"--train.steps={cfg.pose_steps}", f"--train.batch_size={cfg.pose_batch_size}"]
    flags += [f"--output_dir={folder}", "--overwrite=true"]
    stages.run("pretrain_pose", cli("lerobot-orbit-pretrain", *flags), folder / "model.safetensors")
    return folder


def camera(stages: Stages, cfg: StateControlConfig, name: str, ckpt: Path, encoder: Path) -> Path:
    """`ckpt` made to read the camera through the pose encoder; the new checkpoint."""
    out = Path(cfg.out) / "camera" / name
    flags = [f"--policy_path={ckpt}", f"--encoder_path={encoder}", f"--output_dir={out}", "--overwrite"]
    flags.append("--refine" if cfg.refine else "--no-refine")
    module = [str(BIN / "python"), "-m", "lerobot_orbit.policies.orbit_wm.camera"]
    stages.run(f"camera_{name}", [*module, *flags], out / "model.safetensors")
    return out


def control_mix(stages: Stages, data: Path, episodes: int, scripted_seed: int, pose_seed: int) -> Path:
    """The fixed-goal training data: the scripted and the pose-push collections, merged."""
    scripted, pose = data / "pusht_ctrl_scripted", data / "pusht_ctrl_pose"
    collect(stages, scripted.name, scripted, episodes, scripted_seed, "--wander_prob=0.3")
    collect(stages, pose.name, pose, episodes, pose_seed, *POSE_MIX)
    mix = data / "pusht_ctrl_mix"
    merge(stages, {f"local/{scripted.name}": scripted, f"local/{pose.name}": pose}, mix.name, mix)
    return mix


def goal25_held_out(stages: Stages, data: Path, episodes: int) -> Path:
    """goal25's held-out state-only collection (collect seed 2, never trained on)."""
    held_out = data / "pusht_goal25_eval"
    collect(stages, held_out.name, held_out, episodes, 2)
    return held_out


def run_fixed_goal(cfg: StateControlConfig) -> dict:
    cfg.validate()
    out, stages = Path(cfg.out), Stages(Path(cfg.out))
    mix = control_mix(stages, out / "data", cfg.episodes, cfg.scripted_seed, cfg.pose_seed)
    held_out = goal25_held_out(stages, out / "data", cfg.goal25_episodes)
    ckpts = {name: train(stages, cfg, mix, name) for name in cfg.models}
    runs = {
        f"{name}_{v}": stock_eval.load_run(stock(stages, cfg, name, ckpt, v))
        for name, ckpt in ckpts.items()
        for v in ("abs", "rel")
    }
    figures = {
        name: stock_eval.report({k: runs[k] for k in (f"{name}_abs", f"{name}_rel")}, f"{name}_abs")
        for name in ckpts
    }
    if cfg.pixels:
        encoder = pose_encoder(stages, cfg)
        for name, ckpt in ckpts.items():
            seen = camera(stages, cfg, name, ckpt, encoder)
            px = {
                f"{name}_pixels_{v}": stock_eval.load_run(stock(stages, cfg, f"{name}_pixels", seen, v, True))
                for v in ("abs", "rel")
            }
            figures[f"{name}_pixels"] = stock_eval.report(px, f"{name}_pixels_abs")
            for v in ("abs", "rel"):  # the camera's cost, episode by episode
                figures[f"{name}_pixels"][f"{name}_pixels_{v}"][f"vs_{name}_{v}"] = stock_eval.paired(
                    px[f"{name}_pixels_{v}"], runs[f"{name}_{v}"]
                )
    draws = goal25(stages, cfg, ckpts, held_out)
    results = {
        "config": asdict(cfg),
        "stage_seconds": stages.seconds(),
        "lerobot_eval": figures,
        "goal25": draws,
    }
    write(out, results, "gym-pusht's fixed goal from state and from camera frames", figures)
    return results


def run_goal25(cfg: Goal25StateConfig) -> dict:
    cfg.validate()
    out, stages = Path(cfg.out), Stages(Path(cfg.out))
    train_data = out / "data" / "pusht_ctrl_scripted"
    collect(stages, train_data.name, train_data, cfg.episodes, cfg.scripted_seed, "--wander_prob=0.3")
    held_out = goal25_held_out(stages, out / "data", cfg.goal25_episodes)
    ckpts = {name: train(stages, cfg, train_data, name) for name in cfg.models}
    draws = goal25(stages, cfg, ckpts, held_out)
    results = {"config": asdict(cfg), "stage_seconds": stages.seconds(), "goal25": draws}
    write(out, results, "goal25 from state", {})
    return results


def write(out: Path, results: dict, title: str, stock_figures: dict) -> None:
    """results.json and report.md: the stage times, the stock tables, goal25's success rows."""
    lines = [f"# {title}", "", "Stage wall times (s):", ""]
    lines += [f"- {name}: {s}" for name, s in results["stage_seconds"].items()]

    def points(delta: dict) -> str:
        ci = delta["delta_success_ci"]
        return f"{100 * delta['delta_success']:+.1f} points [{100 * ci[0]:+.1f}, {100 * ci[1]:+.1f}]"

    for name, figures in stock_figures.items():
        lines += ["", f"## {name}: stock lerobot-eval", "", stock_eval.table(figures), ""]
        lines.append(f"Paired rel - abs: {points(figures[f'{name}_rel'][f'vs_{name}_abs'])}")
        state = name.removesuffix("_pixels")
        if state != name:
            for v in ("abs", "rel"):
                lines.append(
                    f"Paired pixels - state, {v}: {points(figures[f'{name}_{v}'][f'vs_{state}_{v}'])}"
                )
    write_report(out, results, lines)
