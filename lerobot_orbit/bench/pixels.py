"""goal25 from camera frames, one command (docs/pixels.md):

1. collect: PushT episodes with frames (96 x 96): the training data (seed 1, the control preset's
   behaviour mix), a validation set (seed 3, for choosing settings) and the held-out evaluation
   episodes (seed 2, never trained on, never tuned on);
2. pretrain: the encoder, self-supervised on the training frames (`objective`), with its probe;
3. encode: the latent cache (camera latent ++ observation.state, `--encoder.proprio=true`);
4. train: the control preset on those latents, teacher and λ=16;
5. evaluate: `lerobot-orbit-plan-eval` goal25 on `pairs` pairs of the `split` episodes, two draws
   (plan-eval seeds 0 and 1), both notations, the goal given as a camera frame.

Every stage is a CLI a user would run (`Stages`); `results.json` (stage times, the encoder's
probe beside its random initialisation, each draw's plan-eval rows) and `report.md` under `--out`.
"""

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from lerobot_orbit.bench.stages import Stages, cli, write_report

REPO = Path(__file__).resolve().parents[2]
MODES = {"teacher": "teacher", "lambda_16": "repaired"}


@dataclass
class PixelsConfig:
    """`lerobot-orbit-bench goal25_pixels --out=...`: the budget of the pixel headline."""

    out: str = "outputs/headline/pixels"
    # Episodes with frames: training (seed 1), validation (seed 3), evaluation (seed 2).
    episodes: int = 2000
    val_episodes: int = 50
    eval_episodes: int = 100
    # The encoder: lerobot-orbit-pretrain --train.objective, its steps, extra --train.FIELD=VALUE.
    objective: str = "contrast"
    pretrain_steps: int = 2000
    pretrain: list[str] = field(default_factory=list)
    # The world models: training steps and extra --policy.FIELD=VALUE flags for both.
    steps: int = 24000
    policy: list[str] = field(
        default_factory=lambda: ["balance_proprio=true", "optimizer_decay_steps=24000", "predictor.depth=4"]
    )
    # goal25: pairs per draw, from the eval (held-out) or val episodes; extra --planner.FIELD=VALUE.
    pairs: int = 50
    split: str = "eval"
    planner: list[str] = field(default_factory=list)

    def validate(self) -> None:
        if self.split not in ("eval", "val"):
            raise ValueError(f"--split is eval or val, got {self.split!r}.")
        if min(self.episodes, self.val_episodes, self.eval_episodes, self.steps, self.pairs) < 1:
            raise ValueError("--episodes, --val_episodes, --eval_episodes, --steps and --pairs must be >= 1.")


def run_pixels(cfg: PixelsConfig) -> dict:
    cfg.validate()
    out, stages = Path(cfg.out), Stages(Path(cfg.out))
    data = out / "data"
    sets = {"pusht_pix": (cfg.episodes, 1, 0.3), "pusht_pix_val": (cfg.val_episodes, 3, 0.0)}
    sets["pusht_pix_eval"] = (cfg.eval_episodes, 2, 0.0)
    for name, (n, seed, wander) in sets.items():
        flags = [f"--root={data / name}", f"--repo_id=local/{name}", f"--num_episodes={n}"]
        flags += [f"--seed={seed}", f"--wander_prob={wander}"]
        stages.run(f"collect_{name}", cli("lerobot-orbit-collect", *flags), data / name / "meta")
    dataset = ["--dataset.repo_id=local/pusht_pix", f"--dataset.root={data / 'pusht_pix'}"]
    encoder_dir, cache_dir = out / "encoder", out / "cache"
    flags = [f"--config_path={REPO / 'configs' / 'pretrain_pusht.yaml'}", *dataset]
    flags += [f"--output_dir={encoder_dir}", f"--frames_cache_dir={cache_dir}"]
    flags += [f"--train.objective={cfg.objective}", f"--train.steps={cfg.pretrain_steps}", "--overwrite=true"]
    flags += [f"--train.{p}" for p in cfg.pretrain]
    stages.run("pretrain", cli("lerobot-orbit-pretrain", *flags), encoder_dir / "orbit_encoder.json")
    encoder = ["--encoder.name=resnet", f"--encoder.name_or_path={encoder_dir}", "--encoder.proprio=true"]
    stages.run(
        "encode", cli("lerobot-orbit-encode", *dataset, *encoder, f"--cache_dir={cache_dir}"), cache_dir
    )
    cache = latent_cache(cache_dir, stages.logs / "encode.log")
    ckpts = {}
    for name, mode in MODES.items():
        run = out / "control" / name
        ckpts[name] = run / "checkpoints" / "last" / "pretrained_model"
        flags = [f"--config_path={REPO / 'configs' / 'train_control_pusht.yaml'}", *dataset]
        flags += [f"--output_dir={run}", f"--steps={cfg.steps}", f"--save_freq={cfg.steps}"]
        flags += [f"--policy.orbit.mode={mode}", *[f"--policy.{e.removeprefix('--')}" for e in encoder]]
        flags += [f"--policy.latent_cache={cache}", "--policy.predictor.frame=world"]
        flags += [f"--policy.{p}" for p in cfg.policy]
        stages.run(f"train_{name}", cli("lerobot-orbit-train", *flags), ckpts[name] / "model.safetensors")
    held_out = "pusht_pix_eval" if cfg.split == "eval" else "pusht_pix_val"
    draws = {}
    for seed in (0, 1):
        folder = out / f"goal25_{cfg.split}_seed{seed}"
        flags = [
            f"--config_path={REPO / 'configs' / 'plan_eval_goal25.yaml'}",
            f"--dataset.repo_id=local/{held_out}",
        ]
        flags += [f"--dataset.root={data / held_out}", f"--output_dir={folder}", f"--episodes={cfg.pairs}"]
        flags += [f"--seed={seed}", *[f"--checkpoints.{n}={p}" for n, p in ckpts.items()]]
        flags += [f"--planner.{p}" for p in cfg.planner]
        stages.run(
            f"goal25_{cfg.split}_seed{seed}", cli("lerobot-orbit-plan-eval", *flags), folder / "results.json"
        )
        draws[f"seed{seed}"] = json.loads((folder / "results.json").read_text())["goal25"]
    probe = json.loads((encoder_dir / "orbit_encoder.json").read_text())
    results = {
        "config": asdict(cfg),
        "stage_seconds": stages.seconds(),
        "encoder": {k: probe.get(k) for k in ("settings", "probe_random_init", "probe", "train_s")},
        "goal25": draws,
    }
    write(out, results)
    return results


def latent_cache(cache_dir: Path, log: Path) -> str:
    """The cache folder lerobot-orbit-encode built: the one its summary (the log's last JSON) names."""
    text = log.read_text()
    return json.loads(text[text.rindex("\n{") + 1 : text.rindex("}") + 1])["cache"]


def write(out: Path, results: dict) -> None:
    enc = results["encoder"]
    lines = ["# goal25 from camera frames", "", "Stage wall times (s):", ""]
    lines += [f"- {name}: {s}" for name, s in results["stage_seconds"].items()]
    lines += [
        "",
        f"Encoder probe (held-out episodes): random init {enc['probe_random_init']}, trained {enc['probe']}",
    ]
    write_report(out, results, lines)
