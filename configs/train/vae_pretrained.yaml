# The pretrained vae (pretrained/vae.ckpt) on configs/dataset/pretrained.yaml (random_urdfs 000-299 + clutter scenes).
# make pretrained (scripts/pretrained.py) trains it; the three models train side by side, one thread each, each
# stopped at max_minutes (GQ-CNN 15, the 6-DoF pair 60: it still improved at 15); the best checkpoint on the
# validation objects is kept. Model card: pretrained/README.md.
kind: vae
out: runs/pretrained/vae
seed: 0
gripper: panda
data:
  root: data/pretrained            # python -m dataset_gen output
  label:                        # positives for the VAE = successful grasps
    combine: all
    rules:                      # the label report's best predictor of physics success (docs/labels.md)
      analytic/gfo_margin: {">=": 1.0}
  num_points: 1024
  grasps_per_cloud: 16
  repeats: 1                    # 4x more clouds than the default dataset: one pass per epoch
  augment: z                    # rotate cloud + grasps about the camera axis
  jitter: 0.001
model:
  latent_size: 2
  backbone:
    npoints: [128, 32]
    radii: [0.02, 0.04]
    nsamples: [16, 16]
    mlps: [[32, 64], [64, 128]]
  global_mlp: [128, 128]
  head: [128]
  length_scale: 0.1
kl:
  weight: 0.01
  schedule: linear
  warmup_steps: 2000
prior_samples: 32
max_minutes: 60.0
trainer:
  threads: 1
  max_epochs: 40
  batch_size: 8                 # clouds per batch (x grasps_per_cloud grasps)
  lr: 0.001
  early_stopping_patience: 6
  monitor: val/loss
  monitor_mode: min
