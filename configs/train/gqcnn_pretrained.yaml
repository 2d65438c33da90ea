# The pretrained gqcnn (pretrained/gqcnn.ckpt) on configs/dataset/pretrained.yaml (random_urdfs 000-299 + clutter scenes).
# make pretrained (scripts/pretrained.py) trains it; the three models train side by side, one thread each, each
# stopped at max_minutes (GQ-CNN 15, the 6-DoF pair 60: it still improved at 15); the best checkpoint on the
# validation objects is kept. Model card: pretrained/README.md.
kind: gqcnn
out: runs/pretrained/gqcnn
seed: 0
max_minutes: 15.0
data:
  root: data/pretrained
  label:                 # the label report's best predictor of physics success (docs/labels.md): holds 1x the loads
    combine: all
    rules:
      analytic/gfo_margin: {">=": 1.0}
  balance: pos_weight
  augment:
    rotate_180: 0.5
    depth_noise_std: 0.0005
    mirror: 0.5          # mirror across the jaw axis: with rotate_180 the 4 symmetries of a parallel-jaw crop
  cache_max_mb: 512.0
  stream_shards: 8
model:
  im_size: 32
  conv_channels: [16, 16, 32, 32]
  conv_kernels: [5, 3, 3, 3]
  conv_strides: [2, 1, 1, 1]
  pool: [1, 2, 1, 2]
  image_fc: 128
  pose_fc: 16
  merge_fc: 128
  dropout: 0.2
  normalisation: grasp_depth
trainer:
  max_epochs: 40
  batch_size: 128
  lr: 0.001
  weight_decay: 0.0001
  early_stopping_patience: 8
  monitor: val/auc       # the ranking the planner uses (val loss bottoms out epochs before the AUC peaks)
  monitor_mode: max
  threads: 1
  log_every_n_steps: 20
  progress_bar: true
  resume: true
