# Training preset of the shipped PushT controller (pretrained/orbit_wm_pusht_state, its card):
# the planning-grade world model on the keypoint encoder, trained with Eq. (repair) at lambda 1,
# planned by the guarded control planner (planning/control.py) with its defaults, which are the
# settings measured best on gym-pusht's fixed goal (docs/control.md). This file carries the model's
# shape (hops of 0.5 s, 5 steps each, every step in the window, rolled out 5 times; the keypoint
# latent standardised with a residual prediction read in the block's frame; the agent's velocity
# as input and output; squared-error task loss; a view token) and the budget; `orbit_wm`'s own
# defaults are the paper's audit model (4 s windows, InfoNCE), so the file is needed.
#   lerobot-orbit-train --config_path=configs/train_control_pusht.yaml \
#       --dataset.repo_id=local/pusht_ctrl --dataset.root=outputs/data/pusht_ctrl --output_dir=...
# The shipped model: `lerobot-orbit-bench fixed_goal` (data, this preset, the decaying tail, stock
# lerobot-eval). The teacher: --policy.orbit.mode=teacher.
steps: 40000
batch_size: 512
num_workers: 0
log_freq: 1000
save_freq: 40000
seed: 0
policy:
  type: orbit_wm
  device: cpu
  push_to_hub: false
  encoder:
    name: keypoints
  latent_space: standardised
  velocity: true
  horizon_s: 0.5
  window_points: 5
  hops: 5
  view_token: true
  predictor:
    hidden_dim: 512
    depth: 3
    # Read the scene in the block's own frame, so a contact is one pattern at every pose
    # (models/frames.py). It needs the block's keypoints: the keypoint encoder, or the pose
    # encoder reading them from the camera; from other camera latents pass --policy.predictor.frame=world.
    frame: block
  optimizer_lr: 0.001
  orbit:
    mode: repaired
    # Control's lambda (docs/control.md: 1 against 16 at the full budget, on validation seeds);
    # the paper's audit keeps 16.
    lambda_: 1.0
    task: mse
  planner:
    mode: control
    num_candidates: 32
    # Replan every 3 env steps (0.3 s).
    n_action_steps: 3
    bank_size: 4096
    control:
      goal_steps: 0  # rolling horizon; plan-eval goal25 sets the 25-step deadline
dataset:
  video_backend: pyav
wandb:
  enable: false
  mode: offline
