# Label report: how well each analytic label predicts the physics check (docs/labels.md).
# python eval.py --config configs/eval/labels.yaml [objects.sources=...] [out=DIR] [workers=2]
# 40 random_urdfs objects (700-739: outside the default dataset's ids and the held-out range 850-999) x 50 grasps.
kind: labels
out: runs/labels
seed: 0
workers: 2
objects:
  name: label_report
  sources:
    - kind: random_urdfs
      range: [700, 740]
  skip_bad: true
gripper: panda
sampling:
  num_grasps: 50
aligned:
  enabled: false
analytic:
  friction: 0.5        # = physics mu x pad friction 1.0
  robust:
    num_samples: 10
physics:
  num_trials: 0          # the report scores the nominal trial; perturbed trials add physics/success_rate
bootstrap: 1000
