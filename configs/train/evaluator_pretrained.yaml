# The pretrained evaluator (pretrained/evaluator.ckpt) on configs/dataset/pretrained.yaml (random_urdfs 000-299 + clutter scenes).
# make pretrained (scripts/pretrained.py) trains it; the three models train side by side, one thread each, each
# stopped at max_minutes (GQ-CNN 15, the 6-DoF pair 60: it still improved at 15); the best checkpoint on the
# validation objects is kept. Model card: pretrained/README.md.
kind: evaluator
out: runs/pretrained/evaluator
seed: 0
gripper: panda
data:
  root: data/pretrained
  label:                        # success (same definition as the VAE's positives)
    combine: all
    rules:                      # the label report's best predictor of physics success (docs/labels.md)
      analytic/gfo_margin: {">=": 1.0}
  num_points: 1024
  grasps_per_cloud: 32
  repeats: 1                    # 4x more clouds than the default dataset: one pass per epoch
  augment: z
  jitter: 0.001
  positive_fraction: 0.4
  hard_negative_fraction: 0.3
  hard_negatives:               # perturbed positives that are certain failures:
    translation: [0.005, 0.04]  #   offsets, m
    rotation_deg: [10.0, 60.0]  #   rotations about the grasp centre, deg
    min_distance: 0.012         #   farther than this from every positive (control points, m) ...
    collision_check: true       #   ... or colliding with the object mesh / table on the approach
model:
  backbone:
    npoints: [128, 32]
    radii: [0.02, 0.04]
    nsamples: [16, 16]
    mlps: [[32, 64], [64, 128]]
  finger_points: 3
  gripper_radius: 0.04
  gripper_nsample: 8
  global_mlp: [128, 128]
  head: [128]
max_minutes: 60.0
trainer:
  threads: 1
  max_epochs: 40
  batch_size: 8
  lr: 0.001
  early_stopping_patience: 6
  monitor: val/loss
  monitor_mode: min
