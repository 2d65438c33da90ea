# Fine-tuning the first-stage evaluator (make pretrained's optional onpolicy step; v4 into v5 in the shipped models' recipe) on
# the execution label of the planner's own candidates (docs/sampler.md,
# "The execution label"): the table-mode on-policy grasps of configs/dataset/onpolicy_table_pretrained.yaml are
# positives only where both noisy executions lifted the object (physics/execution_rate counts an approach
# collision as a failure; physics/success_rate leaves such trials out, so a grasp that collides under the
# execution noise could still be a positive). Otherwise evaluator_table_skip_pretrained.yaml: half of each item
# from the on-policy grasps, the read-out head, the best checkpoint on the validation objects kept.
# python train.py --config configs/train/evaluator_exec_pretrained.yaml
base: evaluator_table_skip_pretrained.yaml
out: runs/pretrained/evaluator_exec
data:
  extra_label:                  # their label: both noisy executions (table mode, the benchmarks' noise) lift it
    rules:
      physics/execution_rate: {">=": 0.75}
max_minutes: 12.0               # the <= 2 h recipe's optional fine-tuning round (docs/pretrained.md)
trainer:
  init_from: runs/pretrained/evaluator/checkpoints/best.ckpt  # the first stage (make pretrained passes it)
