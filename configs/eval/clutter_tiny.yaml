# Smoke test of the clutter benchmark (seconds): 2 rounds of 3 objects from random_urdfs 000-009, random and oracle.
#   python eval.py --config configs/eval/clutter_tiny.yaml [scene=pile]
kind: clutter
out: runs/eval_clutter_tiny
scene: packed
rounds: 2
objects_per_round: 3
objects:
  name: clutter_tiny
  sources:
    - kind: random_urdfs
      range: [0, 10]
  size_range: [0.05, 0.12]
  max_stable_poses: 3
  skip_bad: true
policies: [random, oracle]
checkpoints: {gqcnn: null, vae: null, evaluator: null}
seed: 0
gripper: panda
physics:
  mode: table
planner:
  top_k: 1
  cem: {num_iters: 2, num_samples: 32}
oracle:
  sampler: {num_grasps: 30, max_attempts: 2000}
  labels: {norms: [], robust: null, friction_grid: [], volume: false, gfo: {noise: {num_samples: 1}},
           com_line: false, task_epsilon: false, collision: null}
  label: analytic/gfo_nominal
bootstrap: 500
threads: 1
