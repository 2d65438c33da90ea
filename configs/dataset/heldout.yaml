# Held-out dataset: the first 75 of the random_urdfs objects 850-999 that no training or tuning run sees (850-924; the
# clutter benchmark draws from all 150), all in the test split.
# The pretrained models' held-out figures (pretrained/README.md) are measured on it. Same protocol as
# configs/dataset/pretrained.yaml with fewer grasps per object (labels do not depend on how many are sampled).
# Every key is documented in dataset_gen/job/pipeline.py (DatasetConfig) and the modules it names.
name: heldout
seed: 0
objects:
  name: heldout
  sources:
    - kind: random_urdfs
      range: [850, 925]
  size_range: [0.05, 0.15]
  max_stable_poses: 3
  split: {train: 0.0, val: 0.0, test: 1.0}
  skip_bad: true
  density_range: [150.0, 1000.0]  # kg/m^3, log-uniform per object (seeded by the id; docs/objects.md)
  friction_range: [0.3, 0.6]      # pad-object friction per object (pads 1.0; docs/objects.md)
  min_mass: 0.02                  # kg: lower bound for Bullet's contact stability
gripper: panda
sampling:
  num_grasps: 30
aligned:
  per_pose: 20
  max_poses: 3
analytic:
  friction: 0.5
  norms: [L1]
  robust:
    num_samples: 10
    stratified: false  # the committed pretrained models' labels: plain Monte Carlo draws (the default is now a
  gfo:                 # Latin hypercube, with 64 grasp-force samples; docs/labels.md). Drop both pins when the
    noise:             # dataset is next regenerated.
      num_samples: 40
      stratified: false
physics:
  mode: floating
  num_trials: 2
  grip_force: 5.0      # N per finger: the set grasp force, not the gripper's max_force (docs/physics.md)
  shake_cycles: 3      # 5 Hz: 2 cm along the approach (2 g) and 0.2 rad about the closing axis
  max_hand_motion: [0.01, 0.25]  # m, rad the object may move in the hand from closing to the end of the shake
physics_labels:
  enabled: true
camera:
  width: 640
  height: 480
  views_per_pose: 4
max_poses: 3
image:
  crop_size: 96
  out_size: 32
  planar_tol_deg: 10.0
cloud:
  num_points: 1024
shard_size: 2000
