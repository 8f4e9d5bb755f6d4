# The demo's budget (make demo): the paper grid's headline models x 3 seeds on the offline
# protocol, without the n sweep and the axes (they take most of the grid's time).
#   lerobot-orbit-ablate --config_path=configs/ablate_demo.yaml --dataset.root=... --output_dir=...
models: [teacher, orbit_mean, lambda_0, lambda_1, lambda_4, lambda_16]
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
montage_rows: 3
export_checkpoints: true
