# Tiny label report (tests, demo): 4 random_urdfs objects x 12 grasps, ~30 s.
kind: labels
out: runs/labels_tiny
seed: 0
workers: 1
objects:
  name: label_report_tiny
  sources:
    - kind: random_urdfs
      ids: [700, 701, 702, 703]
  skip_bad: true
gripper: panda
sampling:
  num_grasps: 12
aligned:
  enabled: false
analytic:
  friction: 0.5        # = physics mu x pad friction 1.0
  robust:
    num_samples: 10
physics:
  num_trials: 0
bootstrap: 200
