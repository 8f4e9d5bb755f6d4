# The paper's experiment grid (lerobot-orbit-ablate): headline models x 3 seeds, the n sweep with
# lambda x n, and the optimisation/capacity axes, on the offline protocol's budget (appendix A).
# These are lerobot-orbit-ablate's defaults (lerobot_orbit/audit/protocol.py holds the budget);
# the preset only names the sweeps, which other presets turn off.
#   lerobot-orbit-ablate --config_path=configs/ablate_paper.yaml --dataset.root=... --output_dir=...
sweeps: [n, axes]
