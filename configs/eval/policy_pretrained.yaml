# Closed-loop single-object benchmark of the pretrained models on the held-out random_urdfs 850-999
# (configs/dataset/heldout.yaml) under the protocol of policy.yaml (headline: 20 N, nominal execution, structured-light
# depth noise; protocol=stress: 5 N and execution under the physics noise model, docs/protocol.md).
#   python eval.py --config configs/eval/policy_pretrained.yaml [protocol=stress]   (make pretrained runs it)
# Each trial renders one test object on the table in a random stable pose from a random view; every policy plans
# on the same scene and its best grasp is executed in pybullet (table mode). Keys: models/benchmark/policy_eval.py (Config).
base: policy.yaml
out: runs/pretrained/eval/policy
data:
  root: data/heldout            # every object in its test split
gqcnn_checkpoint: pretrained/gqcnn.ckpt
vae_checkpoint: pretrained/vae.ckpt
evaluator_checkpoint: pretrained/evaluator.ckpt
trials: 40                      # per policy (95% Wilson interval at most +-16 points; 200 for +-7): the <= 2 h recipe
oracle:                         # the clutter benchmark's grasp-database oracle on one object (docs/clutter.md)
  label: analytic/gfo_margin    # the robust load capacity, for the stress protocol's noisy execution (the label report's best
  labels: {norms: [], robust: null, friction_grid: [], volume: false, gfo: {noise: {num_samples: 16}},
           com_line: false, task_epsilon: false, collision: null}   # predictor, docs/labels.md), 16 samples
  approach_shifts: [0.0, 0.01]  # ~6 s per (object, pose) on one core: 60 trials take about 6 min
