# The pixel encoder for PushT (lerobot-orbit-pretrain): a two-stage ResNet at 96 px pooled by a
# spatial softmax, trained with the action-conditioned JEPA objective and SIGReg.
#   lerobot-orbit-pretrain --config_path=configs/pretrain_pusht.yaml --dataset.root=... --output_dir=...
camera_key: observation.image
image_size: 96
holdout: 0.2
train:
  objective: jepa
  regulariser: sigreg
  horizon: 4
  batch_size: 64
  steps: 1500
