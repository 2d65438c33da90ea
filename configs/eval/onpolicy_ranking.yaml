# How the pretrained evaluator (v5: v4 fine-tuned on the execution label of its own candidates), v4 (fine-tuned on
# on-policy grasps) and the first-stage one (v3) rank the planner's own candidates on the held-out objects
# (random_urdfs 850-924), mined with v3 (docs/sampler.md):
# python -m models.sixdof.onpolicy --config configs/dataset/onpolicy_pretrained.yaml data.root=data/heldout \
#     splits=[test] out=data/onpolicy_heldout workers=1
# python eval.py --config configs/eval/onpolicy_ranking.yaml
kind: onpolicy_ranking
out: runs/pretrained/eval/onpolicy_ranking
seed: 0
data:
  root: data/heldout
mined: data/onpolicy_heldout
split: test
vae_checkpoint: pretrained/vae.ckpt
evaluators:                     # the first one is the baseline
  v3 (first stage): runs/pretrained/evaluator/checkpoints/best.ckpt
  v4: runs/pretrained/evaluator_onpolicy/checkpoints/best.ckpt
  v5 (shipped): pretrained/evaluator.ckpt
min_success_rate: 0.5
collision_negative: true
thresholds: [0.5, 0.6, 0.7, 0.8]
threads: 1
