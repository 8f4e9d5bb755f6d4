"""LeRobot's TD-MPC in closed loop, stock and through the orbit loss, as one command (docs/tdmpc.md):

    lerobot-orbit-bench tdmpc --out=outputs/headline/tdmpc [--data_root=<a merged state-only mix>]

1. the training data: the fixed-goal headline's two state-only collections merged (or
   `--data_root`, e.g. that headline's `data/pusht_ctrl_mix`), and goal25's held-out collection
   (collect seed 2, never trained on);
2. TD-MPC trained by `lerobot-orbit-train` with `configs/train_tdmpc_pusht.yaml` over
   `--horizon` steps (goal25's goal is 25 steps on; stock TD-MPC trains 5), the loss of each hop
   decayed by `--temporal_decay` (TD-MPC's 0.5 leaves hop 25 a weight of 6e-8): `stock` (TD-MPC's
   own loss) and `lambda_16` (Eq. (repair) over abs and rel), or `lambda_16_cf` (`--models`: that
   plus the simulator's counterfactual supervision);
3. the TD-MPC audit of both on the held-out collection, with the reward and value heads against
   the episodes' returns (`--value`) and what the rollouts know of the scene (`--scene`);
4. goal25 with TD-MPC's latent dynamics planned by the control planner (`lerobot-orbit-plan-eval`,
   two draws of pairs), with the replay and start costs that say what the model predicts;
5. TD-MPC's own MPPI on gym-pusht's fixed goal: stock `lerobot-eval` (the checkpoint as it is,
   `abs`), and the same search written in `abs` and in `rel` by `TDMPCAgent` (no π samples: π was
   trained on abs only), with `hold` on the same env seeds. `--mppi_samples` x `--mppi_iterations`
   replace TD-MPC's 512 x 6 (1.5 s a decision at horizon 5 on one core), each sample rolled
   `--mppi_horizon` steps (TD-MPC's default 5) before its value takes over.

Every stage is skipped once done and refused when its settings changed (`Stages`);
`results.json` and `report.md` land in `--out`.
"""

import json
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lerobot_orbit.bench import stock_eval
from lerobot_orbit.bench.stages import Stages, cli, write_report
from lerobot_orbit.bench.state_control import REPO, control_mix, goal25, goal25_held_out
from lerobot_orbit.core.io import atomic_write_json
from lerobot_orbit.report import tables

PRESET = REPO / "configs" / "train_tdmpc_pusht.yaml"
# stock: TD-MPC's own loss; lambda_16: Eq. (repair) over abs and rel; lambda_16_cf: that, plus the
# simulator's replay of each batch's swapped commands as supervision (2.4x slower at horizon 25).
MODELS = {
    "stock": [],
    "lambda_16": ["--orbit.lambda=16"],
    "lambda_16_cf": ["--orbit.lambda=16", "--orbit.counterfactual=pusht", "--orbit.counterfactual_weight=16"],
}


@dataclass
class TDMPCControlConfig:
    out: str = "outputs/headline/tdmpc"
    # A merged state-only dataset to train on (e.g. the fixed-goal headline's
    # <out>/data/pusht_ctrl_mix); empty: collect the fixed-goal headline's two collections here.
    data_root: str = ""
    episodes: int = 10000
    scripted_seed: int = 1
    pose_seed: int = 4
    # TD-MPC's training: steps, batch, the horizon it rolls its latent over, the hop decay.
    steps: int = 3000
    batch_size: int = 64
    horizon: int = 25
    temporal_decay: float = 0.9
    models: list[str] = field(default_factory=lambda: ["stock", "lambda_16"])
    # goal25: held-out state-only episodes (collect seed 2) and pairs per draw.
    goal25_episodes: int = 300
    goal25_pairs: int = 50
    # TD-MPC's MPPI on the fixed goal: Gaussian samples and iterations a decision.
    mppi_samples: int = 64
    mppi_iterations: int = 3
    # Steps MPPI rolls each sample before TD-MPC's value takes over (TD-MPC's own default, 5: at
    # the trained horizon of 25 a decision costs 5x, about 1 s an env on one core).
    mppi_horizon: int = 5
    # Fixed-goal episodes (env seeds eval_seed, eval_seed + 1, ...), steps an episode, and the
    # processes that play TDMPCAgent's rows.
    eval_episodes: int = 10
    eval_seed: int = 0
    eval_steps: int = 300
    jobs: int = 2

    def validate(self) -> None:
        unknown = set(self.models) - set(MODELS)
        if unknown or not self.models:
            raise ValueError(f"--models takes some of {list(MODELS)}, got {self.models}.")
        if (
            min(self.steps, self.batch_size, self.horizon, self.eval_episodes, self.goal25_pairs, self.jobs)
            < 1
        ):
            raise ValueError(
                "--steps, --batch_size, --horizon, --mppi_horizon, --eval_episodes, --goal25_pairs, --jobs "
                "must be >= 1."
            )
        if not 0 < self.temporal_decay <= 1:
            raise ValueError(f"--temporal_decay must be in (0, 1], got {self.temporal_decay}.")
        if self.data_root and not (Path(self.data_root) / "meta" / "info.json").is_file():
            raise ValueError(f"--data_root={self.data_root}: no LeRobot dataset there (meta/info.json).")


def train(stages: Stages, cfg: TDMPCControlConfig, data: Path, name: str) -> Path:
    run = Path(cfg.out) / "train" / name
    flags = [f"--config_path={PRESET}", f"--dataset.repo_id=local/{data.name}", f"--dataset.root={data}"]
    flags += [
        f"--output_dir={run}",
        f"--steps={cfg.steps}",
        f"--batch_size={cfg.batch_size}",
        "--log_freq=250",
    ]
    flags += [f"--save_freq={max(cfg.steps // 2, 1)}", f"--policy.horizon={cfg.horizon}"]
    flags += [f"--policy.temporal_decay_coeff={cfg.temporal_decay}", *MODELS[name]]
    ckpt = run / "checkpoints" / "last" / "pretrained_model"
    stages.run(f"train_{name}", cli("lerobot-orbit-train", *flags), ckpt / "model.safetensors")
    return ckpt


def audit(stages: Stages, cfg: TDMPCControlConfig, ckpts: dict[str, Path], held_out: Path) -> dict:
    """The TD-MPC audit of each model on the held-out collection, against stock when trained."""
    out = {}
    for name, ckpt in ckpts.items():
        folder = Path(cfg.out) / "audit" / name
        flags = [
            f"--policy_path={ckpt}",
            f"--dataset.repo_id=local/{held_out.name}",
            f"--dataset.root={held_out}",
        ]
        flags += ["--episodes=all", "--env=pusht", "--value=true", "--scene=true", f"--output_dir={folder}"]
        if name != "stock" and "stock" in ckpts:
            flags.append(f"--reference_path={ckpts['stock']}")
        stages.run(f"audit_{name}", cli("lerobot-orbit-audit", *flags), folder / "results.json")
        found = json.loads((folder / "results.json").read_text())
        out[name] = {"model": found["model"], "value": found["value"], "scene": found["scene"]}
        if "make_break" in found:
            out[name]["make_break"] = found["make_break"]
    return out


def stock_mppi(stages: Stages, cfg: TDMPCControlConfig, name: str, ckpt: Path) -> Path:
    """Stock `lerobot-eval` of the checkpoint (TD-MPC's MPPI, abs) on the fixed goal."""
    out = Path(cfg.out) / "lerobot_eval" / name
    flags = [f"--policy.path={ckpt}", "--env.type=pusht", "--env.obs_type=environment_state_agent_pos"]
    flags += [f"--eval.n_episodes={cfg.eval_episodes}", f"--eval.batch_size={cfg.eval_episodes}"]
    flags += ["--eval.use_async_envs=false", "--policy.device=cpu", f"--seed={cfg.eval_seed}"]
    flags += [f"--env.episode_length={cfg.eval_steps}", f"--policy.n_gaussian_samples={cfg.mppi_samples}"]
    flags += [f"--policy.cem_iterations={cfg.mppi_iterations}", f"--policy.horizon={cfg.mppi_horizon}"]
    stages.run(
        f"lerobot_eval_{name}", cli("lerobot-eval", *flags, f"--output_dir={out}"), out / "eval_info.json"
    )
    return out / "eval_info.json"


def agent_row(
    ckpt: str | None, data_root: str, view: str, seeds: list[int], steps: int, planner: dict
) -> dict:
    """One agent on the fixed goal (`hold` when ckpt is None), in a worker process of one thread."""
    import torch

    from lerobot_orbit.audit.tdmpc import load_tdmpc
    from lerobot_orbit.datasets.reading import open_dataset
    from lerobot_orbit.envs.pusht.closed_loop import HoldAgent, fixed_goal_episode, summarise
    from lerobot_orbit.envs.pusht.sim import make_env
    from lerobot_orbit.envs.pusht.tdmpc_agent import TDMPCAgent

    torch.set_num_threads(1)
    if ckpt is None:
        agent = HoldAgent()
    else:
        policy, pre, post, world = load_tdmpc(
            Path(ckpt), open_dataset(f"local/{Path(data_root).name}", data_root)
        )
        agent = TDMPCAgent(policy, pre, post, world, view, **planner)
    env = make_env("environment_state_agent_pos", max_episode_steps=steps + 1)
    rows = []
    for seed in seeds:
        torch.manual_seed(seed)
        rows.append(fixed_goal_episode(agent, env, seed, steps))
    # gym-pusht's reward (lerobot-eval's max_reward): coverage over the env's success threshold, clipped
    threshold = env.unwrapped.success_threshold
    env.close()
    summary = summarise(rows, agent.decision_ms, seed=0)
    max_reward = np.minimum(np.array([r["max_coverage"] for r in rows]) / threshold, 1.0)
    return {**summary, "max_reward": max_reward.tolist(), "successes": [r["success"] for r in rows]}


def agents(stages: Stages, cfg: TDMPCControlConfig, ckpts: dict[str, Path], held_out: Path) -> dict:
    """TDMPCAgent's MPPI in abs and rel for each model, and hold, on stock lerobot-eval's env seeds."""
    folder = Path(cfg.out) / "mppi"
    planner = {"samples": cfg.mppi_samples, "iterations": cfg.mppi_iterations, "horizon": cfg.mppi_horizon}
    seeds = list(range(cfg.eval_seed, cfg.eval_seed + cfg.eval_episodes))
    # lists, not tuples: the settings are compared with their JSON record on a rerun
    jobs = {"hold": [None, "abs"]}
    jobs.update({f"{n}_{v}": [str(c), v] for n, c in ckpts.items() for v in ("abs", "rel")})
    settings = {"planner": planner, "seeds": seeds, "steps": cfg.eval_steps, "rows": jobs}

    def run(_log) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        with ProcessPoolExecutor(cfg.jobs) as pool:
            futures = {
                name: pool.submit(agent_row, c, str(held_out), v, seeds, cfg.eval_steps, planner)
                for name, (c, v) in jobs.items()
            }
            rows = {name: f.result() for name, f in futures.items()}
        atomic_write_json(folder / "rows.json", rows)

    stages.step("mppi_agents", settings, folder / "rows.json", run)
    return json.loads((folder / "rows.json").read_text())


def run_tdmpc_control(cfg: TDMPCControlConfig) -> dict:
    cfg.validate()
    out, stages = Path(cfg.out), Stages(Path(cfg.out))
    data = out / "data"
    if cfg.data_root:
        mix = Path(cfg.data_root)
    else:
        mix = control_mix(stages, data, cfg.episodes, cfg.scripted_seed, cfg.pose_seed)
    held_out = goal25_held_out(stages, data, cfg.goal25_episodes)
    ckpts = {name: train(stages, cfg, mix, name) for name in cfg.models}
    audits = audit(stages, cfg, ckpts, held_out)
    draws = goal25(stages, cfg, ckpts, held_out)
    stock_runs = {name: stock_eval.load_run(stock_mppi(stages, cfg, name, c)) for name, c in ckpts.items()}
    rows = agents(stages, cfg, ckpts, held_out)
    hold = {
        "success": np.asarray(rows["hold"]["successes"], float),
        "max_reward": np.asarray(rows["hold"]["max_reward"]),
    }
    mppi = {}
    for name, run in stock_runs.items():
        mppi[f"{name} (lerobot-eval, abs)"] = {
            **stock_eval.summarise(run),
            "vs_hold": stock_eval.paired(run, hold),
        }
    for name, row in rows.items():
        run = {"success": np.asarray(row["successes"], float), "max_reward": np.asarray(row["max_reward"])}
        mppi[f"{name} (TDMPCAgent)"] = {
            **stock_eval.summarise(run),
            "decision_ms": row["decision_ms"],
            "block_moved_px": row["avg_block_moved_px"],
            **({} if name == "hold" else {"vs_hold": stock_eval.paired(run, hold)}),
        }
    results = {
        "config": asdict(cfg),
        "data": str(mix),
        "stage_seconds": stages.seconds(),
        "audit": audits,
        "goal25": draws,
        "fixed_goal_mppi": mppi,
    }
    write(out, results)
    return results


def write(out: Path, results: dict) -> None:
    lines = [
        "# LeRobot's TD-MPC in closed loop",
        "",
        f"Trained on {results['data']}.",
        "",
        "Stage wall times (s):",
        "",
    ]
    lines += [f"- {name}: {s}" for name, s in results["stage_seconds"].items()]
    audits = results["audit"]
    lines += ["", "## Reward and value heads on the held-out collection", ""]
    lines.append(tables.tdmpc_value_table({name: a["value"] for name, a in audits.items()}))
    lines += ["", "## What the abs rollout knows of the scene (px; no motion in brackets)", ""]
    lines.append(tables.tdmpc_scene_table({name: a["scene"] for name, a in audits.items()}))
    lines += [
        "",
        "## TD-MPC's MPPI on the fixed goal",
        "",
        "| agent | success [95% CI] | avg max reward [95% CI] | vs hold | block moved px | decision ms |",
        "|---|---|---|---|---|---|",
    ]

    def interval(value: float, ci: list, digits: int, sign: str = "") -> str:
        return f"{value:{sign}.{digits}f} [{ci[0]:{sign}.{digits}f}, {ci[1]:{sign}.{digits}f}]"

    for name, m in results["fixed_goal_mppi"].items():
        vs = m.get("vs_hold")
        delta = "" if vs is None else interval(vs["delta_max_reward"], vs["delta_max_reward_ci"], 3, "+")
        success = interval(m["success"], m["success_ci"], 2)
        moved = f"{m['block_moved_px']:.1f}" if "block_moved_px" in m else ""
        ms = f"{m['decision_ms']:.0f}" if "decision_ms" in m else ""
        reward = interval(m["max_reward"], m["max_reward_ci"], 3)
        lines.append(f"| {name} | {success} | {reward} | {delta} | {moved} | {ms} |")
    write_report(out, results, lines)
