# Training preset of the planning-grade PushT world model (closed-loop control).
# Hops of 0.5 s (5 steps at 10 fps, every step in the window) rolled out 5 times for the 25-step
# goal; the keypoint latent standardised with a residual prediction read in the block's frame,
# the agent's velocity as input and output, squared-error task loss, both views with Eq. (repair)
# at lambda 16; its planner is the guarded control planner (planning/control.py).
#   lerobot-orbit-train --config_path=configs/train_control_pusht.yaml \
#       --dataset.repo_id=local/pusht_ctrl --dataset.root=outputs/data/pusht_ctrl --output_dir=...
# Override the mode for the teacher: --policy.orbit.mode=teacher.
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
    # (models/frames.py). Stock lerobot-eval on the fixed goal, 500 episodes, the 20,000-episode
    # recipe of docs/control.md: 49.4% / 46.0% -> 65.4% / 66.8% (abs / rel). It needs the
    # keypoint encoder: from camera latents pass --policy.predictor.frame=world.
    frame: block
  optimizer_lr: 0.001
  orbit:
    mode: repaired
    lambda_: 16.0
    task: mse
  planner:
    mode: control
    num_candidates: 32
    n_action_steps: 5
    bank_size: 4096
    control:
      rounds: 8
      refine_rounds: 8
      refine_elites: 8  # perturb the best 8 so far (validation pairs: 0.85 / 0.83 vs 0.71 / 0.72 for 1)
      goal_steps: 0  # rolling horizon; plan-eval goal25 sets the 25-step deadline
      # gym-pusht's fixed goal: engage a far block, then align close in (validation seeds 7000-7019,
      # 20 episodes, 1,000-episode model: max coverage 0.36 -> 0.50 -> 0.55; goal25 never uses them).
      approach_weight: 0.1
      subgoals:
        align_steps: 10
        # Close in, score the success test's own coverage beside the keypoint distance (validation
        # seeds 7000-7019, the 10,000-episode model: max coverage 0.749 -> 0.827).
        align_coverage: 3.0
        # Close in, pull the agent to where it stands to push the block's worst-placed outline point
        # towards the goal pose, instead of to the block's centre (validation seeds 7000-7049, the
        # 20,000-episode model: success 0.12 -> 0.34, max coverage 0.857 -> 0.904; a later rerun
        # of the same command read success 0.34 again, max coverage 0.859).
        align_push_weight: 0.3
        # Close in, score a plan by its best hop, as the success test holds at any step. With the
        # decaying fine-tune of docs/control.md (validation seeds 7000-7049 and 8000-8049, the
        # 20,000-episode model): success 0.25 -> 0.50; on the model before the tail 0.29 -> 0.32.
        align_every_hop: true
dataset:
  video_backend: pyav
wandb:
  enable: false
  mode: offline
