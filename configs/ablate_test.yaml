# The test suite's tiny budget (tests/test_cli_e2e.py): every code path of lerobot-orbit-ablate
# on the 8-episode fixture in seconds; the figures mean nothing at this size.
budget:
  n_train: 300
  n_test: 64
  seeds: [0, 1]
train:
  steps: 60
  batch_size: 64
  predictor:
    hidden_dim: 64
rollout_hops: 1
montage_rows: 1
sweeps: [n]
ns: [100, 300]
lambdas: [0, 16]
wandb:
  enable: false
