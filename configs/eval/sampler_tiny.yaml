# Smoke test of the sampler evaluation (seconds): physics off, few samples, nominal analytic labels only.
# python eval.py --config configs/eval/sampler_tiny.yaml data.root=DIR vae_checkpoint=... evaluator_checkpoint=...
kind: sampler
out: runs/sampler_eval_tiny
seed: 0
data:
  root: data/tiny
split: test
vae_checkpoint: runs/vae_tiny/checkpoints/best.ckpt
evaluator_checkpoint: runs/evaluator_tiny/checkpoints/best.ckpt
num_samples: 24
max_objects: 1
views_per_object: 2
refine:
  method: gradient
  steps: 3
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
label:                          # nominal force closure (robust labels off for speed)
  rules:
    analytic/force_closure: {">": 0.5}
reference_label:                # the view's labelled positives (coverage): the training label
  combine: all
  rules:
    analytic/gfo_margin: {">=": 1.0}
analytic:
  norms: [L1]
  robust: null
  friction_grid: []
  volume: false
physics:
  enabled: false
antipodal:
  max_attempts: 2000
thresholds: [0.0, 0.25, 0.5, 0.75]
figures: 1
figure_grasps: 5
threads: 1
