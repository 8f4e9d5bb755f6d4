# The paper's experiment grid (lerobot-orbit-ablate): headline models x 3 seeds, the n sweep with
# lambda x n, and the optimisation/capacity axes, on the offline protocol's budget.
#   lerobot-orbit-ablate --config_path=configs/ablate_paper.yaml --dataset.root=... --output_dir=...
models: [teacher, orbit_mean, lambda_0, lambda_1, lambda_4, lambda_16]
seeds: [0, 1, 2]
n_train: 1200
n_test: 384
train:
  steps: 800
  batch_size: 256
  lr: 0.001
  temperature: 0.1
  predictor:
    hidden_dim: 1024
    depth: 2
horizon_s: 4.0
window_points: 16
hops: 2
sweeps: [n, axes]
ns: [150, 300, 600, 1200]
lambdas: [0, 1, 4, 16, 256]
long_steps: 8000
montage_rows: 3
export_checkpoints: true
