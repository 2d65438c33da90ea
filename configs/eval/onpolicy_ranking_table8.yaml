# The ranking of onpolicy_ranking_table.yaml against a precise label: the same held-out candidates (v3's plans on
# random_urdfs 850-924, re-planned bit for bit by the same seeds), each labelled by 8 perturbed executions instead
# of 2 (docs/sampler.md, "How precise the label is"). A 2-trial rate is 0, 0.5 or 1: it caps the AUC any
# evaluator can reach against it near 0.86.
# python -m models.sixdof.onpolicy --config configs/dataset/onpolicy_table_pretrained.yaml data.root=data/heldout \
#     splits=[test] out=data/onpolicy_heldout_table8 evaluator_checkpoint=runs/pretrained/evaluator/checkpoints/best.ckpt \
#     physics.num_trials=8
# python eval.py --config configs/eval/onpolicy_ranking_table8.yaml
kind: onpolicy_ranking
out: runs/pretrained/eval/onpolicy_ranking_table8
seed: 0
data:
  root: data/heldout
mined: data/onpolicy_heldout_table8
split: test
vae_checkpoint: pretrained/vae.ckpt
evaluators:                     # the first one is the baseline
  v3 (first stage): runs/pretrained/evaluator/checkpoints/best.ckpt
  v4: runs/pretrained/evaluator_onpolicy/checkpoints/best.ckpt
  v5 (shipped): pretrained/evaluator.ckpt
success_key: physics/execution_rate
min_success_rate: 0.5           # at least 4 of the 8 noisy executions lift it
collision_negative: true
thresholds: [0.5, 0.6, 0.7, 0.8]
threads: 1
