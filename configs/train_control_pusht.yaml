# Training preset of the planning-grade PushT world model (issue: closed-loop control).
# One hop of 2.5 s (25 steps at 10 fps, every step in the window), the keypoint latent
# standardised with a residual prediction and the agent's velocity as input, squared-error task
# loss, both views with Eq. (repair) at lambda 16; its planner is the guarded control planner.
#   lerobot-orbit-train --config_path=configs/train_control_pusht.yaml \
#       --dataset.repo_id=local/pusht_ctrl --dataset.root=outputs/data/pusht_ctrl --output_dir=...
# Override the mode for the teacher: --policy.orbit.mode=teacher.
steps: 12000
batch_size: 512
num_workers: 0
log_freq: 1000
save_freq: 12000
seed: 0
policy:
  type: orbit_wm
  device: cpu
  push_to_hub: false
  encoder: keypoints
  latent_space: standardised
  velocity: true
  horizon_s: 2.5
  window_points: 25
  hidden_dim: 512
  depth: 3
  optimizer_lr: 0.001
  orbit:
    mode: repaired
    lambda_: 16.0
    task: mse
  planner:
    mode: control
    num_candidates: 32
    rounds: 8
    refine_rounds: 4
    n_action_steps: 5
    goal_steps: 25
    bank_size: 4096
dataset:
  video_backend: pyav
wandb:
  enable: false
  mode: offline
