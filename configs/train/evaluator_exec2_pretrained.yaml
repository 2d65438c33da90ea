# Round 3 (docs/sampler.md, "The execution label"): v5 fine-tuned on its own candidates
# (configs/dataset/onpolicy_exec_pretrained.yaml) beside v4's, with the same execution label: positives are the
# on-policy grasps both noisy executions lift. Otherwise configs/train/evaluator_exec_pretrained.yaml.
# python train.py --config configs/train/evaluator_exec2_pretrained.yaml
base: evaluator_exec_pretrained.yaml
out: runs/pretrained/evaluator_exec2
data:
  extra_grasps: [data/onpolicy_table, data/onpolicy_exec]  # v4's and v5's candidates: configs/dataset/
                                                         #   onpolicy_{table,exec}_pretrained.yaml
trainer:
  init_from: runs/pretrained/evaluator_exec/checkpoints/best.ckpt   # v5 (make pretrained passes it)
max_minutes: 25.0               # as the shipped models' rounds (the <= 2 h recipe's round takes 12)
