# On-policy grasps for fine-tuning the pretrained evaluator: the pretrained planner's own candidates on the
# pretrained dataset's train and val views, labelled by the dataset's physics protocol (docs/sampler.md).
# python -m models.sixdof.onpolicy --config configs/dataset/onpolicy_pretrained.yaml
kind: onpolicy
out: data/onpolicy
seed: 0
data:
  root: data/pretrained
splits: [train, val]
max_objects: 0
vae_checkpoint: pretrained/vae.ckpt
evaluator_checkpoint: runs/pretrained/evaluator/checkpoints/best.ckpt  # v3 (make pretrained passes it)
view_stride: 1                  # every one of each object's 12 views
num_top: 4                      # the plan's 4 best clear grasps (the planner executes the first) ...
num_random: 8                   # ... and 8 of its other clear grasps, drawn uniformly
plan:                           # as the closed-loop planner plans (models/planning/planner.py)
  num_decode: 200
  refine_top_k: 10
  refine_steps: 10
  collision: {opening: max, open_margin: 0.01, approach_offset: 0.05, table_clearance: 0.003}
workers: 2
threads: 1
