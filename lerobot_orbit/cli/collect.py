"""`lerobot-orbit-collect`: scripted PushT rollouts written as a LeRobot dataset.

lerobot-orbit-collect --repo_id=local/pusht_orbit --root=outputs/data/pusht_orbit --num_episodes=200
"""

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from tqdm import tqdm

from lerobot_orbit.cli.common import parse, seed_everything, setup_logging
from lerobot_orbit.envs.pusht.collect import collect, summarize


@dataclass
class CollectConfig:
    # Dataset id written into the metadata (local; nothing is pushed).
    repo_id: str = "local/pusht_orbit"
    # Folder of the new dataset; refused if it exists unless --overwrite=true.
    root: Path | None = None
    # Episodes to roll out (the hub's lerobot/pusht has 206 episodes, 25,650 frames).
    num_episodes: int = 200
    # Seeds the simulator resets and the data policy; the same seed gives the same dataset.
    seed: int = 0
    # Episode length range in env steps (10 fps); a success ends an episode early.
    min_steps: int = 100
    max_steps: int = 160
    # Store frames as mp4 (as the hub's datasets do) or as PNG images.
    use_videos: bool = True
    # false: state-only mode, no rendering and no camera feature (for the keypoint encoder).
    frames: bool = True
    # Share of segments that are smooth random wanders around the agent (planner-like windows).
    wander_prob: float = 0.0
    overwrite: bool = False


def main(argv=None) -> None:
    setup_logging()
    cfg = parse(CollectConfig, argv)
    if cfg.root is None:
        raise SystemExit(
            "error: pass --root=<folder> for the new dataset (hub datasets are read with "
            "--dataset.repo_id by lerobot-orbit-encode/train/audit, not collected)."
        )
    if cfg.num_episodes < 1 or cfg.min_steps < 50 or cfg.max_steps < cfg.min_steps:
        raise SystemExit(
            f"error: need --num_episodes >= 1 and 50 <= --min_steps <= --max_steps, got "
            f"{cfg.num_episodes=} {cfg.min_steps=} {cfg.max_steps=}."
        )
    seed_everything(cfg.seed)
    with tqdm(total=cfg.num_episodes, desc="collect", unit="ep") as bar:
        try:
            stats = collect(
                cfg.repo_id,
                cfg.root,
                cfg.num_episodes,
                cfg.seed,
                cfg.min_steps,
                cfg.max_steps,
                cfg.use_videos,
                cfg.overwrite,
                on_episode=lambda s: bar.update(1),
                frames=cfg.frames,
                wander_prob=cfg.wander_prob,
            )
        except FileExistsError as e:
            raise SystemExit(f"error: {e}") from e
    summary = summarize(stats)
    print(json.dumps({"root": str(cfg.root), **summary}, indent=2))
    (Path(cfg.root) / "meta" / "orbit_collect.json").write_text(
        json.dumps({"config": {k: str(v) for k, v in asdict(cfg).items()}, "summary": summary}, indent=2)
    )


if __name__ == "__main__":
    main()
