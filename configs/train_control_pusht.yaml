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
    # (models/frames.py). It needs the block's keypoints: the keypoint encoder, or the pose
    # encoder reading them from the camera; from other camera latents pass --policy.predictor.frame=world.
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
      refine_elites: 8  # perturb the best 8 so far
      goal_steps: 0  # rolling horizon; plan-eval goal25 sets the 25-step deadline
      # gym-pusht's fixed goal: far off, pull the agent to the block; close in (envs/pusht/align.py),
      # read the cost 10 steps ahead, add the success test's coverage term, pull the agent to the
      # push point (walking around the block when it stands in the way) and score a plan by its
      # best hop. goal25 never uses them. docs/control.md says what each is worth.
      approach_weight: 0.1
      align:
        steps: 10
        coverage: 3.0
        push_weight: 0.3
        every_hop: true
        detour: true
dataset:
  video_backend: pyav
wandb:
  enable: false
  mode: offline
