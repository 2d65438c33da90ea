# On-policy grasps, round 3: the v5 planner's own candidates on the pretrained dataset's train and val views, labelled
# as configs/dataset/onpolicy_table_pretrained.yaml labels v4's (table mode, faithful shapes, the execution label;
# docs/sampler.md, "The execution label"). They fine-tune v5 in configs/train/evaluator_exec2_pretrained.yaml.
# python -m models.sixdof.onpolicy --config configs/dataset/onpolicy_exec_pretrained.yaml
base: onpolicy_table_pretrained.yaml
out: data/onpolicy_exec
seed: 1                         # new planner draws (round 2 drew with seed 0)
view_stride: 1                  # every view (round 2 of the shipped models' recipe mined every view too)
evaluator_checkpoint: runs/pretrained/evaluator_exec/checkpoints/best.ckpt  # v5 (make pretrained passes it)
