# ALOHA, the second morphology: the paper's protocol on gym-aloha's bimanual cube transfer
# (50 fps, 14-D joint positions), collected with
#   lerobot-orbit-collect --env.type=aloha --frames=false --num_episodes=80 --min_steps=500 \
#       --wander_prob=0.2 --root=outputs/data/aloha_orbit
# Window: the protocol's 16 points over Delta = 4 s (200 steps at 50 fps); the grippers (dims 6
# and 13) stay absolute in every view. Encoder: the ALOHA state (joints + cube pose); pass
# --encoder.name=ijepa --encoder.camera_key=observation.images.top for the frozen ViT on the top
# camera. Only what differs from lerobot-orbit-ablate's defaults is written here.
#   lerobot-orbit-ablate --config_path=configs/ablate_aloha.yaml --dataset.root=... --output_dir=...
encoder:
  name: aloha_state
exclude_dims: [6, 13]
models: [teacher, orbit_mean, lambda_0, lambda_16]
sweeps: []
montage_rows: 0
export_checkpoints: false
