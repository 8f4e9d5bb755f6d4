# ALOHA, the second morphology: the paper's protocol on gym-aloha's bimanual cube transfer
# (50 fps, 14-D joint positions), collected with
#   lerobot-orbit-collect --env.type=aloha --frames=false --num_episodes=80 --min_steps=500 \
#       --wander_prob=0.2 --root=outputs/data/aloha_orbit
# Window: 16 points over Delta = 4 s (200 steps); the grippers (dims 6 and 13) stay absolute in
# every view. Encoder: the ALOHA state (joints + cube pose); pass --encoder.name=ijepa
# --encoder.camera_key=observation.images.top for the frozen ViT on the top camera.
#   lerobot-orbit-ablate --config_path=configs/ablate_aloha.yaml --dataset.root=... --output_dir=...
encoder:
  name: aloha_state
exclude_dims: [6, 13]
models: [teacher, orbit_mean, lambda_0, lambda_16]
seeds: [0, 1, 2]
n_train: 1200
n_test: 384
train:
  steps: 800
  batch_size: 256
  predictor:
    hidden_dim: 1024
    depth: 2
horizon_s: 4.0
window_points: 16
hops: 2
sweeps: []
montage_rows: 0
export_checkpoints: false
