"""`lerobot-orbit-collect`: scripted rollouts written as a LeRobot dataset.

    lerobot-orbit-collect --root=outputs/data/pusht_orbit --num_episodes=200
    lerobot-orbit-collect --env.type=aloha --root=outputs/data/aloha_orbit --num_episodes=50

`--env.type=pusht` (gym-pusht, 10 fps, the scripted pusher) or `aloha` (gym-aloha's bimanual
cube transfer, 50 fps, 14-D joint positions; rendering uses `MUJOCO_GL=egl`).
"""

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from lerobot_orbit.cli.common import config_record, parse, seed_everything, setup_logging

# Per environment: (default repo_id, min_steps, max_steps, shortest allowed episode).
ENV_DEFAULTS = {"pusht": ("local/pusht_orbit", 100, 160, 50), "aloha": ("local/aloha_orbit", 400, 400, 20)}


@dataclass
class EnvArgs:
    # pusht | aloha.
    type: str = "pusht"
    # ALOHA only: the top camera's stored size (rendered at this size, not resized).
    image_height: int = 96
    image_width: int = 128


@dataclass
class CollectConfig:
    env: EnvArgs = field(default_factory=EnvArgs)
    # Dataset id written into the metadata (local; nothing is pushed); default per env.
    repo_id: str | None = None
    # Folder of the new dataset; refused if it exists unless --overwrite=true.
    root: Path | None = None
    # Episodes to roll out (the hub's lerobot/pusht has 206 episodes, 25,650 frames).
    num_episodes: int = 200
    # Seeds the simulator resets and the data policy; the same seed gives the same dataset.
    seed: int = 0
    # Episode length range in env steps (PushT 100-160 at 10 fps, a success ends it early;
    # ALOHA 400 = 8 s at 50 fps).
    min_steps: int | None = None
    max_steps: int | None = None
    # Store frames as mp4 (as the hub's datasets do) or as PNG images.
    use_videos: bool = True
    # false: state-only mode, no rendering and no camera feature (for the keypoint encoder).
    frames: bool = True
    # Share of segments that are smooth random wanders around the agent (planner-like windows).
    wander_prob: float = 0.0
    # PushT: share of segments that are short slow pushes towards random target poses (the small
    # contacts a precise placement needs; see envs/pusht/sim.py ScriptedPusher).
    pose_push_prob: float = 0.0
    # PushT: share of episodes whose block starts near a random target pose (instead of at
    # gym-pusht's reset), which the pose pushes then aim at.
    near_start_prob: float = 0.0
    # PushT: share of those target poses that is gym-pusht's goal pose (256, 256, pi/4); 0 keeps
    # the fixed goal out of the targets.
    goal_pose_share: float = 0.0
    overwrite: bool = False


def resolve(cfg: CollectConfig) -> CollectConfig:
    """Fill the per-environment defaults and check the values, naming the flag."""
    if cfg.env.type not in ENV_DEFAULTS:
        raise SystemExit(f"error: unknown --env.type={cfg.env.type!r}; expected one of {list(ENV_DEFAULTS)}.")
    repo_id, lo, hi, shortest = ENV_DEFAULTS[cfg.env.type]
    cfg.repo_id = cfg.repo_id or repo_id
    cfg.min_steps = lo if cfg.min_steps is None else cfg.min_steps
    cfg.max_steps = max(hi, cfg.min_steps) if cfg.max_steps is None else cfg.max_steps
    if cfg.root is None:
        raise SystemExit(
            "error: pass --root=<folder> for the new dataset (hub datasets are read with "
            "--dataset.repo_id by lerobot-orbit-encode/train/audit, not collected)."
        )
    if not 0.0 <= cfg.wander_prob + cfg.pose_push_prob <= 0.92:
        raise SystemExit(
            f"error: --wander_prob + --pose_push_prob must lie in [0, 0.92] (random segments take "
            f"0.08), got {cfg.wander_prob} + {cfg.pose_push_prob}."
        )
    pusht_only = {
        "pose_push_prob": cfg.pose_push_prob,
        "near_start_prob": cfg.near_start_prob,
        "goal_pose_share": cfg.goal_pose_share,
    }
    for name, value in pusht_only.items():
        if not 0.0 <= value <= 1.0:
            raise SystemExit(f"error: --{name} is a probability in [0, 1], got {value}.")
        if cfg.env.type == "aloha" and value:
            raise SystemExit(f"error: --{name} is a PushT behaviour; leave it at 0 with --env.type=aloha.")
    if cfg.num_episodes < 1 or cfg.min_steps < shortest or cfg.max_steps < cfg.min_steps:
        raise SystemExit(
            f"error: need --num_episodes >= 1 and {shortest} <= --min_steps <= --max_steps, got "
            f"{cfg.num_episodes=} {cfg.min_steps=} {cfg.max_steps=}."
        )
    return cfg


def run_collect(cfg: CollectConfig, on_episode) -> tuple[list, dict]:
    """(episode statistics, summary) of one collection into cfg.root."""
    common = dict(
        use_videos=cfg.use_videos,
        overwrite=cfg.overwrite,
        on_episode=on_episode,
        frames=cfg.frames,
        wander_prob=cfg.wander_prob,
    )
    where = (cfg.repo_id, cfg.root, cfg.num_episodes, cfg.seed, cfg.min_steps, cfg.max_steps)
    if cfg.env.type == "aloha":
        os.environ.setdefault("MUJOCO_GL", "egl")
        from lerobot_orbit.envs.aloha.collect import collect_aloha, summarize_aloha

        stats = collect_aloha(*where, image_size=(cfg.env.image_height, cfg.env.image_width), **common)
        return stats, summarize_aloha(stats)
    from lerobot_orbit.envs.pusht.collect import collect, summarize

    stats = collect(
        *where,
        pose_push_prob=cfg.pose_push_prob,
        near_start_prob=cfg.near_start_prob,
        goal_pose_share=cfg.goal_pose_share,
        **common,
    )
    return stats, summarize(stats)


def main(argv=None) -> None:
    setup_logging()
    cfg = resolve(parse(CollectConfig, argv))
    seed_everything(cfg.seed)
    with tqdm(total=cfg.num_episodes, desc="collect", unit="ep") as bar:
        try:
            _, summary = run_collect(cfg, on_episode=lambda s: bar.update(1))
        except FileExistsError as e:
            raise SystemExit(f"error: {e}") from e
    print(json.dumps({"root": str(cfg.root), **summary}, indent=2))
    (Path(cfg.root) / "meta" / "orbit_collect.json").write_text(
        json.dumps({"config": config_record(cfg), "summary": summary}, indent=2)
    )


if __name__ == "__main__":
    main()
