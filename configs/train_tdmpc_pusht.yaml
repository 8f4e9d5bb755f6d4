# Training preset of LeRobot's own TD-MPC on the project's state-only PushT data (gym-pusht's
# coverage reward is in `next.reward`). TD-MPC's defaults, but with the state and the block
# keypoints min-max normalised (stock leaves them in pixels, 0-512) and a CPU-sized budget.
#   stock:    lerobot-orbit-train --config_path=configs/train_tdmpc_pusht.yaml \
#                 --dataset.repo_id=local/pusht_ctrl --dataset.root=outputs/data/pusht_ctrl --output_dir=...
#   repaired: the same with --orbit.lambda=16 (Eq. (repair) over abs and rel, lambda 16);
#   pooled:   the same with --orbit.mode=pooled --orbit.lambda=0.
steps: 1500
batch_size: 64
num_workers: 0
log_freq: 500
save_freq: 1500
seed: 0
policy:
  type: tdmpc
  device: cpu
  push_to_hub: false
  normalization_mapping:
    VISUAL: IDENTITY
    STATE: MIN_MAX
    ENV: MIN_MAX
    ACTION: MIN_MAX
dataset:
  video_backend: pyav
wandb:
  enable: false
  mode: offline
