# Smoke test of the closed-loop benchmark (a handful of trials on the tiny dataset's test objects):
#   python eval.py --config configs/eval/policy_tiny.yaml
# Needs the tiny checkpoints (configs/train/*_tiny.yaml); drop a policy with e.g. policies=[gqcnn,random,oracle].
kind: policy
out: runs/eval_policy_tiny
data:
  root: null                    # null: the dataset folder the first learned policy's checkpoint records
split: test
policies: [gqcnn, vae, random, oracle]
gqcnn_checkpoint: runs/gqcnn_tiny/checkpoints/best.ckpt
vae_checkpoint: runs/vae_tiny/checkpoints/best.ckpt
evaluator_checkpoint: runs/evaluator_tiny/checkpoints/best.ckpt
trials: 4
seed: 0
physics:
  mode: table
planner:
  top_k: 1
  cem: {num_iters: 2, num_samples: 32}
  num_samples_6dof: 64
  refine_steps: 2
oracle:                         # the clutter benchmark's grasp-database oracle on one object (docs/clutter.md)
  sampler: {num_grasps: 30, approaches_per_pair: 8, max_attempts: 2000}   # a partial mapping: unset keys take
                                # SamplerConfig's own defaults, not the oracle's (approaches_per_pair 8)
  label: analytic/gfo_nominal   # load capacity at the object's pose, its own mass and friction (docs/labels.md)
threads: 1                      # torch threads: 1 is fastest for the planners' small batches
