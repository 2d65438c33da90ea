# On-policy grasps, round 3: the v5 planner's own candidates on the pretrained dataset's train and val views, labelled
# as configs/dataset/onpolicy_table_pretrained.yaml labels v4's (table mode, faithful shapes, the execution label;
# docs/sampler.md, "The execution label"). They fine-tune v5 in configs/train/evaluator_exec2_pretrained.yaml.
# python -m models.sixdof.onpolicy --config configs/dataset/onpolicy_exec_pretrained.yaml
kind: onpolicy
out: data/onpolicy_exec
seed: 1                         # new planner draws (round 2 drew with seed 0)
data:
  root: data/pretrained
splits: [train, val]
max_objects: 0
vae_checkpoint: pretrained/vae.ckpt
evaluator_checkpoint: runs/pretrained/evaluator_exec/checkpoints/best.ckpt  # v5 (make pretrained passes it)
view_stride: 1                  # every one of each object's 12 views
num_top: 4                      # the plan's 4 best clear grasps (the planner executes the first) ...
num_random: 8                   # ... and 8 of its other clear grasps, drawn uniformly
plan:                           # as the closed-loop planner plans (models/planning/planner.py)
  num_decode: 200
  refine_top_k: 10
  refine_steps: 10
  collision: {opening: max, open_margin: 0.01, approach_offset: 0.05, table_clearance: 0.003}
physics:                        # over the dataset's protocol (floating hand, legacy shapes)
  mode: table
  decomposition: {max_outside: 0.002}
workers: 2
threads: 1
