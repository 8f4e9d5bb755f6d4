"""A shipped model: a checkpoint folder with its LeRobot-style card and the stock evaluation behind it.

    python -m lerobot_orbit.bench.card --model=state --checkpoint=<pretrained_model folder> \\
        --eval abs=<lerobot-eval output_dir> --eval rel=<lerobot-eval output_dir> \\
        --out=pretrained/orbit_wm_pusht_state

`--out` receives what `lerobot-eval --policy.path=<out>` loads (config.json, model.safetensors,
train_config.json, the processors, a camera model's `pose_encoder/`), `eval_info.json` (each
notation's stock `lerobot-eval` eval_info.json, keyed by notation) and `README.md`: the model card
(YAML front matter, what the model reads, the command that rebuilds it, the evaluation table with
95% bootstrap intervals and avg_max_reward, the paired rel - abs difference). The card's text per
model is `MODELS` below; its figures are read off the runs, never written by hand.
"""

import argparse
import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from lerobot_orbit.bench import stock_eval
from lerobot_orbit.bench.state_control import StateControlConfig
from lerobot_orbit.core.errors import OrbitInputError
from lerobot_orbit.core.io import replace_dir

# What a checkpoint folder holds that a shipped model keeps (the rest is training state).
KEEP = (
    "config.json",
    "model.safetensors",
    "train_config.json",
    "policy_preprocessor.json",
    "policy_postprocessor.json",
    "orbit_split.json",
    "pose_encoder",
)
KEEP_PREFIXES = ("policy_preprocessor_step_", "policy_postprocessor_step_")

STATE_ENV = "--env.type=pusht --env.obs_type=environment_state_agent_pos"
PIXEL_ENV = (
    "--env.type=pusht --env.obs_type=pixels_agent_pos --env.observation_height=96 --env.observation_width=96"
)
EVAL_FLAGS = "--eval.n_episodes=500 --eval.batch_size=50 --eval.use_async_envs=false --seed=0"


@dataclass(frozen=True)
class ModelText:
    """The words of one shipped model's card; every figure comes from its runs."""

    title: str
    summary: str
    reads: str
    env_flags: str


# The headline that rebuilds all three (λ=1 and the teacher from state, λ=1 read from the camera).
REBUILD = "lerobot-orbit-bench fixed_goal --out=outputs/headline/fixed_goal"
MODELS: dict[str, ModelText] = {
    "state": ModelText(
        title="orbit_wm on PushT from state (Eq. (repair) at λ=1)",
        summary=(
            "A latent world model of gym-pusht trained with the orbit-consistency loss over the "
            "`abs` and `rel` action views, planned by the guarded control planner (32 candidates a "
            "round) to gym-pusht's fixed goal. The same checkpoint plans in either notation."
        ),
        reads="`observation.environment_state` (the block's 8 keypoints) and `observation.state` (the agent)",
        env_flags=STATE_ENV,
    ),
    "pixels": ModelText(
        title="orbit_wm on PushT from the camera (the state model reading 96 x 96 frames)",
        summary=(
            "The state model's predictor, unchanged, reading the block's keypoints off the camera "
            "through a pose encoder trained here on frames drawn from recorded states (supervised by "
            "their keypoints; `pose_encoder/`), refined by render and compare. No simulator state is "
            "read while acting."
        ),
        reads="`observation.image` (96 x 96 RGB) and `observation.state` (the agent) only",
        env_flags=PIXEL_ENV,
    ),
    "teacher": ModelText(
        title="orbit_wm teacher on PushT from state (the `abs` view only)",
        summary=(
            "The same model and budget trained on the canonical `abs` view alone: the notation trap. "
            "It controls in `abs` and collapses when the same planner writes its candidates in `rel`."
        ),
        reads="`observation.environment_state` (the block's 8 keypoints) and `observation.state` (the agent)",
        env_flags=STATE_ENV,
    ),
}


def checkpoint_files(checkpoint: Path) -> list[Path]:
    """The files and folders of `checkpoint` that a shipped model keeps."""
    keep = [p for p in sorted(checkpoint.iterdir()) if p.name in KEEP or p.name.startswith(KEEP_PREFIXES)]
    names = {p.name for p in keep}
    for required in ("config.json", "model.safetensors"):
        if required not in names:
            raise OrbitInputError(
                f"--checkpoint={checkpoint} has no {required}: pass a pretrained_model folder."
            )
    return keep


def training_lines(config: dict, train_config: dict, encoder: dict | None = None) -> list[str]:
    """What the checkpoint was trained on and with, read off its config.json and train_config.json
    (and a camera model's pose encoder, its `orbit_encoder.json`)."""
    orbit, bench = config["orbit"], StateControlConfig()
    objective = (
        "the `abs` view alone (teacher)"
        if orbit["mode"] == "teacher"
        else f"Eq. (repair) over the `{'`, `'.join(orbit['views'])}` views at λ={orbit['lambda_']:g}"
    )
    return [
        f"- **Objective**: {objective}, task loss `{orbit['task']}`.",
        f"- **Model**: MLP {config['predictor']['hidden_dim']} x {config['predictor']['depth']}, hops of "
        f"{config['horizon_s']} s x {config['hops']}, predictor frame `{config['predictor']['frame']}`.",
        f"- **Data**: `{train_config['dataset']['repo_id']}`, two state-only scripted collections of "
        f"{bench.episodes:,} episodes (collect seeds {bench.scripted_seed} and {bench.pose_seed}) merged.",
        f"- **Budget**: {bench.steps:,} steps of batch {train_config['batch_size']}, then a "
        f"{bench.tail_steps:,}-step decaying tail (training seed {train_config['seed']}).",
    ] + ([] if encoder is None else [pose_encoder_line(encoder)])


def pose_encoder_line(encoder: dict) -> str:
    """The pose encoder's training and its probe on held-out episodes, off its orbit_encoder.json."""
    s, episodes = encoder["settings"], len(encoder["train_episodes"]) + len(encoder["heldout_episodes"])
    return (
        f"- **Pose encoder** (`pose_encoder/`): {encoder['encoder']}, {s['steps']:,} steps of "
        f"{s['batch_size']} frames on `{encoder['dataset']['repo_id']}` ({episodes:,} state-only episodes, "
        f"frames drawn from their states); block keypoints read on held-out episodes at "
        f"{encoder['probe']['block_px']:.2f} px, refined by render and compare while acting."
    )


def perturbation_lines(results: dict) -> list[str]:
    """The camera perturbations' table (`benchmarks/camera_perturbations.py`'s results.json): the
    block's reading on held-out frames as shipped and with the camera registered
    (`--policy.encoder.register=both`), and, where measured, closed-loop success."""
    notations = [v for v in ("abs", "rel") if any(v in r for r in results.values())]
    registered = all("both" in r["reading"] for r in results.values())
    lines = [
        "## A real camera: moved, light, colour, noise",
        "",
        "The block's reading on held-out frames drawn from recorded states, then perturbed "
        "(`benchmarks/camera_perturbations.py`, `--env.type=pusht_camera` for `lerobot-eval`): the "
        "90th percentile of the mean keypoint error in workspace pixels (the fixed goal needs about "
        "2.5), refined by render and compare as shipped"
        + (
            ", and with the camera registered to the simulator's first (`--policy.encoder.register=both`"
            ", [docs/camera.md](../../docs/camera.md)): its mean, p90 and mean angle error."
            if registered
            else "."
        ),
        "",
    ]
    head = "| perturbation | as shipped p90 |"
    rule = "|---|---|"
    if registered:
        head += " registered px | registered p90 | registered angle rad |"
        rule += "---|---|---|"
    for v in notations:
        head += f" {v} success |"
        rule += "---|"
    lines += [head, rule]
    for name, r in results.items():
        row = f"| {name} | {r['reading']['refined']['p90_px']:.2f} |"
        if registered:
            g = r["reading"]["both"]
            row += f" {g['mean_px']:.2f} | {g['p90_px']:.2f} | {g['angle_rad']:.3f} |"
        for v in notations:
            if v in r:
                lo, hi = r[v]["success_ci"]
                how = " registered" if r[v].get("register") in ("geometry", "light", "both") else ""
                row += f" {100 * r[v]['success']:.1f}% [{100 * lo:.0f}, {100 * hi:.0f}]"
                row += f" ({r[v]['episodes']}{how}) |"
            else:
                row += " not run |"
        lines.append(row)
    if not notations:
        lines += ["", "Closed-loop success under these perturbations was not measured for this card."]
    return [*lines, ""]


def episode_counts(figures: dict[str, dict]) -> str:
    """'500 episodes a notation', or each notation's count where they differ."""
    counts = {n: r["episodes"] for n, r in figures.items()}
    if len(set(counts.values())) == 1:
        return f"{next(iter(counts.values()))} episodes a notation"
    return "Episodes: " + ", ".join(f"{c} (`{n}`)" for n, c in counts.items())


def card(
    name: str,
    text: ModelText,
    figures: dict[str, dict],
    seed: int,
    training: list[str],
    perturbations: dict | None = None,
) -> str:
    """The model card (README.md) of shipped model `name`."""
    folder = f"pretrained/{name}"
    evals = "\n".join(
        f"lerobot-eval --policy.path={folder} {text.env_flags} \\\n    {EVAL_FLAGS}"
        + ("" if notation == "abs" else f" --policy.planner.notation={notation}")
        for notation in figures
    )
    lines = [
        "---",
        "license: apache-2.0",
        "library_name: lerobot",
        "pipeline_tag: robotics",
        "tags: [lerobot, robotics, world-model, orbit_wm, pusht]",
        "datasets: [generated in gym-pusht by lerobot-orbit-collect]",
        "---",
        "",
        f"# {text.title}",
        "",
        text.summary,
        "",
        f"- **Reads**: {text.reads}; writes absolute targets in [0, 512]² for gym-pusht.",
        "- **Policy type**: `orbit_wm`, from the `lerobot_policy_orbit` plugin (`pip install -e .` in "
        "this repository).",
        "",
        "## Evaluate",
        "",
        "```bash",
        evals,
        "```",
        "",
        f"## Stock `lerobot-eval` on gym-pusht's fixed goal (`--seed={seed}`)",
        "",
        f"{episode_counts(figures)}. Success is gym-pusht's: coverage "
        "of the goal above 0.95 within 300 steps. Intervals are 2,000 bootstrap draws over episodes; "
        "`eval_info.json` holds every episode of each run.",
        "",
        stock_eval.table(figures),
    ]
    paired = {
        n: r[f"vs_{next(iter(figures))}"] for n, r in figures.items() if len(figures) > 1 and n != "abs"
    }
    for notation, delta in paired.items():
        lo, hi = delta["delta_success_ci"]
        equal = len({r["episodes"] for r in figures.values()}) == 1
        shared = "" if equal else f" (the first {delta['episodes']})"
        lines += [
            "",
            f"Paired on the same episodes{shared}, `{notation}` − `abs`: {100 * delta['delta_success']:+.1f} "
            f"points [{100 * lo:+.1f}, {100 * hi:+.1f}].",
        ]
    if perturbations:
        lines += ["", *perturbation_lines(perturbations)]
    lines += ["", "## Training", "", *training, ""]
    lines += [
        "Rebuild it, with the other shipped models (stage by stage, resumable; about 3 hours on 2 cores):"
    ]
    lines += ["", "```bash", REBUILD, "```", ""]
    return "\n".join(lines)


PERTURBATIONS_FILE = "perturbations.json"


def ship(
    name: str,
    model: str,
    checkpoint: Path,
    runs: dict[str, Path],
    out: Path,
    seed: int = 0,
    perturbations: Path | None = None,
) -> Path:
    """Write shipped model `name` (text `MODELS[model]`) to `out`, atomically; returns `out`.
    `perturbations`: a `benchmarks/camera_perturbations.py` results.json, kept in the folder and
    tabled in the card."""
    if model not in MODELS:
        raise OrbitInputError(f"--model={model!r}: expected one of {list(MODELS)}")
    files = checkpoint_files(checkpoint)
    loaded = {notation: stock_eval.load_run(path) for notation, path in runs.items()}
    figures = stock_eval.report(loaded, next(iter(loaded)))
    infos = {
        n: json.loads(((p / "eval_info.json") if p.is_dir() else p).read_text()) for n, p in runs.items()
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        staged = Path(tmp) / name
        staged.mkdir()
        for f in files:
            (shutil.copytree if f.is_dir() else shutil.copy2)(f, staged / f.name)
        (staged / "eval_info.json").write_text(json.dumps(infos, indent=2) + "\n")
        config = json.loads((checkpoint / "config.json").read_text())
        train_config = json.loads((checkpoint / "train_config.json").read_text())
        perturbed = None
        if perturbations is not None:
            perturbed = json.loads(Path(perturbations).read_text())
            (staged / PERTURBATIONS_FILE).write_text(json.dumps(perturbed, indent=2) + "\n")
        encoder = checkpoint / "pose_encoder" / "orbit_encoder.json"
        encoder = json.loads(encoder.read_text()) if encoder.is_file() else None
        training = training_lines(config, train_config, encoder)
        text = card(name, MODELS[model], figures, seed, training, perturbed)
        (staged / "README.md").write_text(text)
        replace_dir(staged, out)
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model", required=True, choices=list(MODELS))
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--eval", action="append", required=True, metavar="NOTATION=DIR")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seed", type=int, default=0, help="the lerobot-eval --seed of the runs")
    parser.add_argument(
        "--perturbations", type=Path, help="benchmarks/camera_perturbations.py's results.json"
    )
    args = parser.parse_args(argv)
    runs = dict(item.split("=", 1) for item in args.eval)
    try:
        print(
            ship(
                args.out.name,
                args.model,
                args.checkpoint,
                {k: Path(v) for k, v in runs.items()},
                args.out,
                args.seed,
                args.perturbations,
            )
        )
    except (OrbitInputError, FileNotFoundError, ValueError) as e:
        raise SystemExit(f"error: {e}") from e


if __name__ == "__main__":
    main()
