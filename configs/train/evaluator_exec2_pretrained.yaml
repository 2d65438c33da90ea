# Round 3 (docs/sampler.md, "The execution label"): v5 fine-tuned on its own candidates
# (configs/dataset/onpolicy_exec_pretrained.yaml) beside v4's, with the same execution label: positives are the
# on-policy grasps both noisy executions lift. Otherwise configs/train/evaluator_exec_pretrained.yaml.
# python train.py --config configs/train/evaluator_exec2_pretrained.yaml
kind: evaluator
out: runs/pretrained/evaluator_exec2
seed: 0
gripper: panda
data:
  root: data/pretrained
  label:                        # success: the dataset's own physics check (2 trials, floating hand; as 6-DoF
    combine: all                #   GraspNet / ACRONYM train theirs). v2 learned analytic/gfo_margin >= 1 (the VAE's
    rules:                      #   positives): held-out AUC vs physics 0.66 pooled / 0.70 per object (docs/sampler.md)
      physics/success_rate: {">=": 0.5}
  extra_grasps: [data/onpolicy_table, data/onpolicy_exec]  # v4's and v5's candidates: configs/dataset/
                                                         #   onpolicy_{table,exec}_pretrained.yaml
  extra_fraction: 0.5           # half of each item: the view's on-policy grasps (their own success mix)
  extra_label:                  # their label: both noisy executions (table mode, the benchmarks' noise) lift it
    rules:
      physics/execution_rate: {">=": 0.75}
  extra_collision_negative: true  # an on-policy grasp whose physics approach collided is a failure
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
  arch: grasp_frame             # v3: the cloud seen from the gripper (models/sixdof/grasp_frame.py); v2: pointnet2
  grasp_frame: {num_points: 128, point_mlp: [64, 128, 256], coarse_points: 64, coarse_mlp: [64, 128]}
  backbone:                     # (pointnet2 only)
    npoints: [128, 32]
    radii: [0.02, 0.04]
    nsamples: [16, 16]
    mlps: [[32, 64], [64, 128]]
  finger_points: 3
  gripper_radius: 0.04
  gripper_nsample: 8
  global_mlp: [128, 128]
  head: [128]
  head_skip: true               # a linear read-out beside the head: no score ceiling at sigmoid(bias)
max_minutes: 25.0
trainer:
  threads: 1
  max_epochs: 40
  batch_size: 8
  lr: 0.0003
  init_from: runs/pretrained/evaluator_exec/checkpoints/best.ckpt   # v5 (make pretrained passes it)
  early_stopping_patience: 6
  monitor: val/loss
  monitor_mode: min
