# Held-out dataset: the first 75 of the random_urdfs objects 850-999 that no training or tuning run sees (850-924; the
# clutter benchmark draws from all 150), all in the test split.
# The pretrained models' held-out figures (pretrained/README.md) are measured on it. Same protocol and sensor noise as
# configs/dataset/pretrained.yaml with fewer grasps per object (labels do not depend on how many are sampled), and
# every grasp simulated (the GQ-CNN is scored against physics too).
# Every key is documented in dataset_gen/job/pipeline.py (DatasetConfig) and the modules it names.
base: pretrained.yaml
name: heldout
objects:
  name: heldout
  sources:
    - kind: random_urdfs
      range: [850, 925]
  split: {train: 0.0, val: 0.0, test: 1.0}
sampling:
  num_grasps: 30
aligned:
  per_pose: 20
physics_labels:
  max_grasps: 0        # every grasp
scenes: {count: 0}     # no clutter scenes
cloud:
  clean_depth: false   # the clouds with the sensor's noise, as the models meet them in use (the training set's are clean)
