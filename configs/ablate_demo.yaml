# The demo's budget (make demo): the paper grid's headline models x 3 seeds on the offline
# protocol (lerobot-orbit-ablate's defaults), without the n sweep and the axes (they take most of
# the grid's time).
#   lerobot-orbit-ablate --config_path=configs/ablate_demo.yaml --dataset.root=... --output_dir=...
sweeps: []
