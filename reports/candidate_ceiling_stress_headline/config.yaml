kind: candidate_ceiling
out: /root/s37/reports/candidate_ceiling
benchmark: configs/eval/policy_pretrained.yaml
data: null
objects:
  name: heldout
  sources:
  - kind: random_urdfs
    ids: []
    range:
    - 850
    - 925
    names: []
    shape: null
    size: []
    path: null
    pattern: null
    scale: 1.0
  size_range:
  - 0.05
  - 0.15
  fit_size: true
  max_rescale: 50.0
  gripper_fill: 0.8
  density: null
  density_range:
  - 150.0
  - 1000.0
  friction: null
  friction_range:
  - 0.3
  - 0.6
  mass: null
  min_mass: 0.02
  max_stable_poses: 3
  min_pose_probability: 0.02
  watertight_fallback: convex_hull
  skip_bad: true
  split:
    train: 0.0
    val: 0.0
    test: 1.0
  seed: 0
trials: 60
benchmark_overrides: []
protocols:
  stress:
  - protocol=stress
  headline:
  - protocol=headline
policies:
- vae
- oracle
top_k: 16
selection_trials: 8
measure_trials: 8
ks:
- 1
- 2
- 4
- 8
- 16
robust_rate: 0.75
plot_target: 0.85
