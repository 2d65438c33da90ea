# The pretrained 6-DoF VAE sampler + evaluator on the held-out random_urdfs 850-999 vs random and antipodal baselines.
# python eval.py --config configs/eval/sampler_pretrained.yaml   (pretrained/README.md)
kind: sampler
out: runs/pretrained/eval/sampler
seed: 0
data:
  root: data/heldout
split: test
vae_checkpoint: pretrained/vae.ckpt
evaluator_checkpoint: pretrained/evaluator.ckpt
num_samples: 200
max_objects: 12                 # of the 75 held-out objects (time: ~20 s a view with physics trials per sampled set)
views_per_object: 2
methods: [vae, vae_refined, random, antipodal]
refine:
  method: gradient
  steps: 10
  step_translation: 0.002        # first step, m (normalised gradient steps)
  step_rotation_deg: 2.0         # first step, deg
  decay: 0.9                     # step-size factor per step
plan_collision:                 # the planner's collision test (models/sixdof/collision.py), as the physics check runs
  opening: max                  # PhysicsConfig.opening: the jaws approach fully open ("width": width + open_margin)
  open_margin: 0.01
  approach_offset: 0.05         # PhysicsConfig.pregrasp_offset: boxes swept back along the approach
  table_clearance: 0.0
refine_collision: true          # vae_refined: reject refinement steps that create a planner collision
plan:                           # the planner's order, timed per view: decode -> drop collisions -> refine top-k
  num_decode: 200
  refine_top_k: 10
  refine_steps: 10
label:                          # analytic success of a sampled grasp (labels computed on the true mesh)
  rules:
    analytic/p_force_closure: {">=": 0.5}   # robust force closure under the label noise model
reference_label:                # the view's labelled positives (coverage): the training label
  combine: all
  rules:
    analytic/gfo_margin: {">=": 1.0}
analytic:
  norms: [L1]
  robust: {num_samples: 10}
  friction_grid: []
  volume: false
table: true
physics:
  enabled: true
  max_grasps: 20                # random subset per set and view
  min_success_rate: 0.5
  protocol: {num_trials: 5}
coverage:
  max_distance: 0.02
  max_angle_deg: 30.0
thresholds: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95]
targets: [0.4, 0.7]             # physics success >= 0.7 at coverage >= 0.4 (vae_refined)
figures: 2
