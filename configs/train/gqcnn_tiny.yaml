# GQ-CNN on the tiny dataset (python -m dataset_gen --config configs/dataset/tiny.yaml --out data/tiny).
# Trains in well under 2 minutes on 2 CPU cores; used by tests and the demo.
kind: gqcnn
out: runs/gqcnn_tiny
seed: 0
max_minutes: 2.0
data:
  root: data/tiny
  label:
    combine: all
    rules:
      analytic/gfo_margin: {">=": 1.0}      # the label report's best label (docs/labels.md)
  balance: pos_weight
  augment:
    rotate_180: 0.5
    depth_noise_std: 0.0
  cache_max_mb: 256.0
model:
  im_size: 32
  conv_channels: [8, 8, 16, 16]
  conv_kernels: [5, 3, 3, 3]
  conv_strides: [2, 1, 1, 1]
  pool: [1, 2, 1, 2]
  image_fc: 64
  pose_fc: 16
  merge_fc: 64
  dropout: 0.2
  normalisation: grasp_depth
trainer:
  max_epochs: 60
  batch_size: 64
  lr: 0.003
  weight_decay: 0.01
  early_stopping_patience: 15
  monitor: val/loss
  monitor_mode: min
  threads: 1
  log_every_n_steps: 5
  progress_bar: true
  resume: true
