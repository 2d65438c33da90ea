# The ranking of onpolicy_ranking_table.yaml against a precise label: the same held-out candidates (v3's plans on
# random_urdfs 850-924, re-planned bit for bit by the same seeds), each labelled by 8 perturbed executions instead
# of 2 (docs/sampler.md, "How precise the label is"). A 2-trial rate is 0, 0.5 or 1: it caps the AUC any
# evaluator can reach against it near 0.86.
# python -m models.sixdof.onpolicy --config configs/dataset/onpolicy_table_pretrained.yaml data.root=data/heldout \
#     splits=[test] out=data/onpolicy_heldout_table8 evaluator_checkpoint=runs/pretrained/evaluator/checkpoints/best.ckpt \
#     physics.num_trials=8 view_stride=1
# python eval.py --config configs/eval/onpolicy_ranking_table8.yaml
base: onpolicy_ranking_table.yaml
out: runs/pretrained/eval/onpolicy_ranking_table8
mined: data/onpolicy_heldout_table8
min_success_rate: 0.5           # the same threshold: at least 4 of the 8 noisy executions lift it
