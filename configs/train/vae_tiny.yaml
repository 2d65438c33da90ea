# Smoke-test VAE run (seconds on a laptop CPU). python train.py --config configs/train/vae_tiny.yaml data.root=DIR
kind: vae
out: runs/vae_tiny
seed: 0
gripper: panda
data:
  root: data/tiny
  label:
    combine: all
    rules:                      # the label report's best label (docs/labels.md)
      analytic/gfo_margin: {">=": 1.0}
  num_points: 256
  grasps_per_cloud: 8
  augment: z
model:
  latent_size: 2
  backbone:
    npoints: [64, 16]
    radii: [0.02, 0.04]
    nsamples: [8, 8]
    mlps: [[16, 32], [32, 64]]
  global_mlp: [64, 64]
  head: [64]
kl:
  weight: 0.01
  schedule: linear
  warmup_steps: 20
prior_samples: 8
trainer:
  max_epochs: 2
  batch_size: 4
  lr: 0.002
  early_stopping_patience: 0
  progress_bar: false
  threads: 1
  log_every_n_steps: 1
