"""`lerobot-orbit-plan-eval`: closed-loop planning in gym-pusht with the repaired world model.

    lerobot-orbit-plan-eval --checkpoints.teacher=outputs/ablate/checkpoints/teacher \\
        --checkpoints.lambda_16=outputs/ablate/checkpoints/lambda_16 \\
        --dataset.root=outputs/data/pusht_orbit --output_dir=outputs/plan_eval

Rows: each checkpoint planning in `abs` and in `rel`, plus the baselines: a random policy,
`hold` (the agent stays where it starts: the no-op floor), (fixed_goal) the data's scripted pusher
aimed at the goal pose with no model, and (goal25) the replay of the dataset actions (the oracle).

`--protocols=[transfer_cube]` is gym-aloha's cube transfer (`envs/aloha/closed_loop.py`): `hold`
and the data's transfer script (reading the simulator's state) with gym-aloha's staged rates. No
ALOHA world model is planned yet, so it takes no checkpoint.
Writes results.json shaped
{PROTOCOL: {MODEL: {NOTATION: {"success", "success_ci", "decision_ms", "episodes"}}}} and a
markdown table; `--videos=N` saves the first N episodes of each row as GIFs.

A checkpoint is an orbit_wm world model (planned by its own planner settings) or a LeRobot TD-MPC
(`config.json` type `tdmpc`, stock or trained with `--orbit.*`): its latent dynamics planned by the
same control planner (`envs/pusht/tdmpc_agent.TDMPCControlAgent`), with the control preset's
search (`TDMPC_PLANNER`), over windows of `--tdmpc_horizon` steps.
"""

import copy
import json
import logging
import sys
from dataclasses import dataclass, field, fields, is_dataclass
from functools import partial
from pathlib import Path

import draccus
import torch
from tqdm import tqdm

from lerobot_orbit.cli.common import (
    DatasetArgs,
    config_record,
    parse,
    run_metadata,
    run_or_exit,
    seed_everything,
    setup_logging,
    write_results,
)
from lerobot_orbit.core.views import VIEWS, check_view_names
from lerobot_orbit.envs.pusht.closed_loop import (
    HoldAgent,
    PlannerAgent,
    RandomAgent,
    ReplayAgent,
    ScriptedAgent,
    fixed_goal_episode,
    goal25_episode,
    obs_type_for,
    summarise,
)
from lerobot_orbit.envs.pusht.goal25 import goal25_pairs, prediction_error
from lerobot_orbit.envs.pusht.sim import make_env
from lerobot_orbit.planning.config import ControlConfig, PlannerConfig
from lerobot_orbit.policies.orbit_wm.checkpoint import load_orbit_checkpoint
from lerobot_orbit.report.tables import table

log = logging.getLogger(__name__)
PROTOCOLS = ("fixed_goal", "goal25", "transfer_cube")
BASELINES = ("random", "hold", "scripted", "replay")
# Extra columns of each protocol's table (keys of its rows).
EXTRA_COLUMNS = {
    "fixed_goal": ["avg_max_coverage"],
    "goal25": [
        "avg_block_err_px",
        "avg_angle_err_rad",
        "avg_agent_err_px",
        "avg_predicted_cost",
        "avg_realised_cost",
    ],
    "transfer_cube": ["touched", "lifted", "left_touched"],
}


def pop_named_flags(argv: list[str], group: str) -> tuple[dict[str, str], list[str]]:
    """Split `--group.NAME=VALUE` flags (any NAME) from the rest of argv.

    draccus parses a dict field only as one `--group={a: x, b: y}` value; the dotted spelling
    lets every model be named on its own flag, as `--checkpoints.lambda_64=PATH`.
    """
    named, rest = {}, []
    prefix = f"--{group}."
    for a in argv:
        if a.startswith(prefix) and "=" in a:
            name, value = a[len(prefix) :].split("=", 1)
            named[name] = value
        else:
            rest.append(a)
    return named, rest


@dataclass
class PlanEvalConfig:
    # Model name -> checkpoint folder: `--checkpoints.teacher=PATH --checkpoints.lambda_64=PATH`.
    checkpoints: dict[str, str] = field(default_factory=dict)
    # Any planner field for every checkpoint: `--planner.control.rounds=4 --planner.notation=rel`.
    planner: dict[str, str] = field(default_factory=dict)
    # Dataset whose held-out episodes give the goal25 start/goal pairs.
    dataset: DatasetArgs = field(default_factory=DatasetArgs)
    output_dir: Path = Path("outputs/plan_eval")
    protocols: list[str] = field(default_factory=lambda: ["fixed_goal", "goal25"])
    notations: list[str] = field(default_factory=lambda: list(VIEWS))
    episodes: int = 50
    # Episodes of the fixed_goal protocol when they should differ from --episodes (goal25 pairs).
    fixed_goal_episodes: int | None = None
    # fixed_goal: steps per episode; goal25: dataset steps between start and goal, and the step budget.
    max_steps: int = 300
    goal_offset: int = 25
    goal_budget: int = 25
    videos: int = 0
    seed: int = 0
    # fixed_goal: plan episode i with the random stream of vector-env row i mod batch_size, as
    # stock lerobot-eval --eval.batch_size=N plans its rows (with --seed=0 in both, the same
    # episodes decision for decision).
    batch_size: int = 1
    # TD-MPC checkpoints: env steps each plan spans (its latent dynamics rolled step by step).
    tdmpc_horizon: int = 25


def save_gif(frames: list, path: Path) -> None:
    from PIL import Image

    images = [Image.fromarray(f).resize((256, 256)) for f in frames[::2]]
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=200, loop=0)


def fixed_goal_count(cfg: PlanEvalConfig) -> int:
    return cfg.episodes if cfg.fixed_goal_episodes is None else cfg.fixed_goal_episodes


def evaluate_row(agent, protocol: str, cfg: PlanEvalConfig, pairs, name: str, bar) -> dict:
    env = make_env(obs_type_for(agent), max_episode_steps=max(cfg.max_steps, cfg.goal_budget) + 1)
    episodes = []
    n = fixed_goal_count(cfg) if protocol == "fixed_goal" else len(pairs)
    for i in range(n):
        frames = [] if i < cfg.videos else None
        if protocol == "fixed_goal":
            seed, row = cfg.seed * 1000 + i, i % cfg.batch_size
            episodes.append(fixed_goal_episode(agent, env, seed, cfg.max_steps, frames, row))
        else:
            p = pairs[i]
            episodes.append(
                goal25_episode(
                    agent, env, p.start_state, p.goal_state, p.goal_frames, p.replay, cfg.goal_budget, frames
                )
            )
        if frames:
            save_gif(frames, Path(cfg.output_dir) / "videos" / f"{protocol}_{name}_{i}.gif")
        bar.update(1)
    env.close()
    return summarise(episodes, agent.decision_ms, cfg.seed)


# The control preset's search (configs/train_control_pusht.yaml) for a TD-MPC, which carries no
# planner settings of its own.
TDMPC_PLANNER = PlannerConfig(
    mode="control",
    n_action_steps=5,
    control=ControlConfig(rounds=8, refine_rounds=8, refine_elites=8),
)


def configure(policy, cfg: PlanEvalConfig):
    """An orbit_wm checkpoint's own planner settings with plan-eval's overrides (`configure_planner`)."""
    configure_planner(policy.config.planner, cfg)
    return policy


def configure_planner(p: PlannerConfig, cfg: PlanEvalConfig) -> PlannerConfig:
    """Planner settings with `--planner.FIELD=VALUE` overrides (the one place a planner knob is set
    from plan-eval; a nested field is dotted, `--planner.control.align.steps=0`), and plan-eval's seed."""
    for name, value in cfg.planner.items():
        *groups, leaf = name.split(".")
        target = p
        for group in groups:
            target = getattr(target, group, None)
            if target is None or not is_dataclass(target):
                raise ValueError(f"--planner.{name}: no such planner group {group!r}.")
        types = {f.name: f.type for f in fields(target)}
        if leaf not in types or is_dataclass(getattr(target, leaf)):
            raise ValueError(f"--planner.{name}: no such planner field; known: {sorted(types)}.")
        setattr(target, leaf, draccus.decode(types[leaf], value))
    p.seed = cfg.seed
    try:
        p.__post_init__()  # the checkpoint's planner settings with these overrides must still agree
    except ValueError as e:
        raise ValueError(f"--planner overrides {dict(cfg.planner)}: {e}") from e
    return p


def checkpoint_type(path: Path) -> str | None:
    """The policy type a checkpoint folder's config.json names (None when it has none)."""
    try:
        return json.loads((path / "config.json").read_text()).get("type")
    except (OSError, ValueError, AttributeError):
        return None  # load_orbit_checkpoint says what is wrong with it


def load_planners(cfg: PlanEvalConfig) -> dict:
    """Model name -> a maker of its planning agent in a notation, for every checkpoint."""
    makers = {}
    for name, path in cfg.checkpoints.items():
        flag = f"--checkpoints.{name}"
        if checkpoint_type(Path(path)) == "tdmpc":
            from lerobot_orbit.audit.tdmpc import load_tdmpc
            from lerobot_orbit.datasets.reading import open_dataset
            from lerobot_orbit.envs.pusht.tdmpc_agent import TDMPCControlAgent

            dataset = open_dataset(cfg.dataset.repo_id, cfg.dataset.root)  # a stock checkpoint's view stats
            policy, pre, _post, world = load_tdmpc(Path(path), dataset, flag)
            planner = configure_planner(copy.deepcopy(TDMPC_PLANNER), cfg)
            makers[name] = partial(
                TDMPCControlAgent, policy, pre, world, planner=planner, horizon=cfg.tdmpc_horizon
            )
        else:
            makers[name] = partial(PlannerAgent, configure(load_orbit_checkpoint(Path(path), flag), cfg))
    return makers


def validate(cfg: PlanEvalConfig) -> None:
    """Refuse bad flags before any checkpoint is loaded or any episode is run."""
    bad = [p for p in cfg.protocols if p not in PROTOCOLS]
    if bad:
        raise ValueError(f"unknown --protocols {bad}; expected a subset of {list(PROTOCOLS)}.")
    check_view_names(cfg.notations, flag="--notations")
    for flag, value, low in (
        ("--episodes", cfg.episodes, 1),
        ("--fixed_goal_episodes", fixed_goal_count(cfg), 1),
        ("--max_steps", cfg.max_steps, 1),
        ("--goal_offset", cfg.goal_offset, 1),
        ("--goal_budget", cfg.goal_budget, 1),
        ("--videos", cfg.videos, 0),
        ("--batch_size", cfg.batch_size, 1),
        ("--tdmpc_horizon", cfg.tdmpc_horizon, 1),
    ):
        if value < low:
            raise ValueError(f"{flag} must be >= {low}, got {value}.")
    if cfg.checkpoints and "transfer_cube" in cfg.protocols:
        raise ValueError(
            "--protocols=[transfer_cube] plans no checkpoint yet (no ALOHA world model is planned): "
            "run it without --checkpoints for its baselines, and PushT's protocols in another call."
        )
    if not cfg.checkpoints and "goal25" in cfg.protocols:  # the fixed goal's baselines run alone
        raise ValueError(
            "pass at least one checkpoint, e.g. --checkpoints.lambda_16=<folder> (or "
            "--protocols=[fixed_goal] for the baselines alone)."
        )
    clash = [n for n in cfg.checkpoints if n in BASELINES]
    if clash:
        raise ValueError(f"--checkpoints names {clash} are taken by the baselines {list(BASELINES)}.")


def run(cfg: PlanEvalConfig) -> dict:
    validate(cfg)
    seed_everything(cfg.seed)
    makers = load_planners(cfg)
    pairs = (
        goal25_pairs(
            cfg.dataset.repo_id, cfg.dataset.root, cfg.checkpoints, cfg.episodes, cfg.goal_offset, cfg.seed
        )
        if "goal25" in cfg.protocols
        else []
    )
    results: dict = {}
    for protocol in cfg.protocols:
        if protocol == "transfer_cube":
            results[protocol] = transfer_cube(cfg)
            continue
        rows = [(m, nt, make(notation=nt)) for m, make in makers.items() for nt in cfg.notations]
        rows.append(("random", "abs", RandomAgent(cfg.seed)))
        rows.append(("hold", "abs", HoldAgent()))
        if protocol == "fixed_goal":
            rows.append(("scripted", "abs", ScriptedAgent(cfg.seed)))
        if protocol == "goal25":
            rows.append(("replay", "abs", ReplayAgent()))
        total = sum(fixed_goal_count(cfg) if protocol == "fixed_goal" else len(pairs) for _ in rows)
        with tqdm(total=total, desc=protocol, unit="ep") as bar:
            for model, notation, agent in rows:
                bar.set_postfix_str(f"{model}/{notation}")
                row = evaluate_row(agent, protocol, cfg, pairs, f"{model}_{notation}", bar)
                if protocol == "goal25" and isinstance(agent, PlannerAgent):
                    row["model_error"] = prediction_error(agent.policy, pairs, notation)
                elif protocol == "goal25" and hasattr(agent, "prediction_error"):  # a TD-MPC
                    row["model_error"] = agent.prediction_error(pairs)
                results.setdefault(protocol, {}).setdefault(model, {})[notation] = row
    out = {
        **results,
        "meta": {
            **run_metadata("cpu"),
            "seed": cfg.seed,
            "config": config_record(cfg),
        },
    }
    write_results(cfg.output_dir, out, markdown(results))
    return out


def transfer_cube(cfg: PlanEvalConfig) -> dict:
    """gym-aloha's cube transfer: hold and the transfer script, `--episodes` each."""
    from lerobot_orbit.envs.aloha import closed_loop, sim

    scene = sim.load()
    rows = {"hold": closed_loop.HoldAgent(), "scripted": closed_loop.ScriptedAgent(scene)}
    out = {}
    with tqdm(total=len(rows) * cfg.episodes, desc="transfer_cube", unit="ep") as bar:
        for name, agent in rows.items():
            bar.set_postfix_str(name)
            episodes = []
            for i in range(cfg.episodes):
                episodes.append(closed_loop.transfer_episode(agent, scene, cfg.seed * 1000 + i))
                bar.update(1)
            out[name] = {agent.notation: closed_loop.summarise(episodes, agent.decision_ms, cfg.seed)}
    return out


# orbit_wm rows: pixels and standardised units; TD-MPC rows: its latent's squared distance to the
# goal after the replay and at the start, and the goal's rank by it (TDMPCControlAgent).
ERROR_COLUMNS = (
    ("block_keypoint_err_px", 1),
    ("latent_mse", 3),
    ("agent_err_px", 1),
    ("replay_cost", 3),
    ("start_cost", 3),
    ("goal_rank", 1),
)


def markdown(results: dict) -> str:
    """One table per protocol; goal25 adds the final goal errors, which separate rows at 0 success."""
    parts = []
    for protocol, models in results.items():
        extra = EXTRA_COLUMNS[protocol]
        rows = [
            [m, nt, f"{r['success']:.2f}", "[{:.2f}, {:.2f}]".format(*r["success_ci"])]
            + [f"{r[k]:.3f}" if k in r else "-" for k in extra]
            + [f"{r['decision_ms']:.2f}", str(r["episodes"]), str(r["env_steps"])]
            for m, per in models.items()
            for nt, r in per.items()
        ]
        header = ["model", "notation", "success", "95% CI", *[k.removeprefix("avg_") for k in extra]]
        parts += [f"### {protocol}", table([*header, "decision ms", "episodes", "env steps"], rows), ""]
        errors = [
            [m, nt, str(e["horizon_steps"])]
            + [f"{e[k]:.{digits}f}" if k in e else "-" for k, digits in ERROR_COLUMNS]
            for m, per in models.items()
            for nt, r in per.items()
            if (e := r.get("model_error"))
        ]
        if errors:
            header = [
                "model",
                "notation",
                "horizon steps",
                "block keypoint err px",
                "latent mse",
                "agent err px",
                "replay cost",
                "start cost",
                "goal rank",
            ]
            parts += ["Held-out prediction error at the goal (dataset actions):", table(header, errors), ""]
        failed = [
            [m, nt, *(f"{f[k]:.2f}" for k in ("block_xy", "angle", "agent_xy"))]
            for m, per in models.items()
            for nt, r in per.items()
            if (f := r.get("failed_on"))
        ]
        if failed:
            header = ["model", "notation", "block xy >= 20 px", "angle >= pi/9", "agent xy >= 20 px"]
            parts += [
                "Fraction of episodes failing each part of the success test:",
                table(header, failed),
                "",
            ]
    return "\n".join(parts)


def main(argv=None) -> None:
    setup_logging()
    named, rest = pop_named_flags(list(sys.argv[1:] if argv is None else argv), "checkpoints")
    planner, rest = pop_named_flags(rest, "planner")
    cfg = parse(PlanEvalConfig, rest)
    cfg.checkpoints = {**cfg.checkpoints, **named}
    cfg.planner = {**cfg.planner, **planner}
    with torch.no_grad():  # not the process-wide switch: a caller's own training keeps its grads
        out = run_or_exit(run, cfg)
    print(markdown({k: v for k, v in out.items() if k != "meta"}))


if __name__ == "__main__":
    main()
