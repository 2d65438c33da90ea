# How the evaluators rank the planner's own held-out candidates by the outcome the closed loop judges: the same
# candidates as onpolicy_ranking.yaml (v3's plans on random_urdfs 850-924), labelled in table mode with faithful
# shapes, success = the execution rate (a perturbed approach collision fails; docs/sampler.md, "The execution label"):
# python -m models.sixdof.onpolicy --config configs/dataset/onpolicy_table_pretrained.yaml data.root=data/heldout \
#     splits=[test] out=data/onpolicy_heldout_table evaluator_checkpoint=runs/pretrained/evaluator/checkpoints/best.ckpt \
#     view_stride=1
# python eval.py --config configs/eval/onpolicy_ranking_table.yaml
base: onpolicy_ranking.yaml     # the same data, VAE and evaluators
out: runs/pretrained/eval/onpolicy_ranking_table
mined: data/onpolicy_heldout_table
success_key: physics/execution_rate
min_success_rate: 0.5           # at least one of the two noisy executions lifts it (v5 trained on both: 0.75)
