# How the evaluators rank the planner's own held-out candidates by the outcome the closed loop judges: the same
# candidates as onpolicy_ranking.yaml (v3's plans on random_urdfs 850-924), labelled in table mode with faithful
# shapes, success = the execution rate (a perturbed approach collision fails; docs/sampler.md, "The execution label"):
# python -m models.sixdof.onpolicy --config configs/dataset/onpolicy_table_pretrained.yaml data.root=data/heldout \
#     splits=[test] out=data/onpolicy_heldout_table evaluator_checkpoint=runs/pretrained/evaluator/checkpoints/best.ckpt
# python eval.py --config configs/eval/onpolicy_ranking_table.yaml
kind: onpolicy_ranking
out: runs/pretrained/eval/onpolicy_ranking_table
seed: 0
data:
  root: data/heldout
mined: data/onpolicy_heldout_table
split: test
vae_checkpoint: pretrained/vae.ckpt
evaluators:                     # the first one is the baseline
  v3 (first stage): runs/pretrained/evaluator/checkpoints/best.ckpt
  v4: runs/pretrained/evaluator_onpolicy/checkpoints/best.ckpt
  v5 (shipped): pretrained/evaluator.ckpt
success_key: physics/execution_rate
min_success_rate: 0.5           # at least one of the two noisy executions lifts it (v5 trained on both: 0.75)
collision_negative: true
thresholds: [0.5, 0.6, 0.7, 0.8]
threads: 1
