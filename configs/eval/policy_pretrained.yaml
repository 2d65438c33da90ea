# Closed-loop single-object benchmark of the pretrained models on the held-out random_urdfs 850-999
# (configs/dataset/heldout.yaml), harder than policy.yaml: depth noise on, execution under the physics noise model.
#   python eval.py --config configs/eval/policy_pretrained.yaml       (make pretrained runs it; pretrained/README.md)
# Each trial renders one test object on the table in a random stable pose from a random view; every policy plans
# on the same scene and its best grasp is executed in pybullet (table mode). Keys: models/benchmark/policy_eval.py (Config).
kind: policy
out: runs/pretrained/eval/policy
data:
  root: data/heldout            # every object in its test split
split: test
max_objects: 0                  # 0: every test object (trials cycle through them)
policies: [gqcnn, vae, random, oracle]
gqcnn_checkpoint: pretrained/gqcnn.ckpt
vae_checkpoint: pretrained/vae.ckpt
evaluator_checkpoint: pretrained/evaluator.ckpt
trials: 60                      # per policy (95% Wilson interval at most +-13 points; 200 for +-7) to fit the session
seed: 0
gripper: null                   # null: the dataset's gripper
camera:                         # Dex-Net 2.0 view sphere: 0.65-0.75 m, within 10 degrees of vertical
  width: 640
  height: 480
  fx: 525.0
  fy: 525.0
  radius_range: [0.65, 0.75]
  elevation_range: [0.0, 0.1745]
noise:                          # a structured-light sensor: 1 mm correlated noise, dropped pixels at edges (training: clean)
  gamma_shape: null
  gaussian_sigma: 0.001
  edge_dropout_prob: 0.3
  dropout_prob: 0.005
physics:
  mode: table
perturb_execution: true         # execute with the physics noise model (pose, friction, COM)
use_true_mask: false            # false: the planners segment the object against the table themselves
planner:
  top_k: 1
  use_cem: true
  cem: {num_iters: 3, num_samples: 50, elite_frac: 0.25, num_components: 3}
  num_samples_6dof: 200              # decode 200, drop collisions, refine the 10 best clear (docs/sampler.md)
  refine_steps: 10
oracle:                         # the clutter benchmark's grasp-database oracle on one object (docs/clutter.md)
  sampler: {num_grasps: 320, approaches_per_pair: 8, max_attempts: 6000}
  label: analytic/gfo_margin    # execution is noisy here: the robust load capacity (the label report's best
  labels: {norms: [], robust: null, friction_grid: [], volume: false, gfo: {noise: {num_samples: 16}},
           com_line: false, task_epsilon: false, collision: null}   # predictor, docs/labels.md), 16 samples
  approach_shifts: [0.0, 0.01]  # ~6 s per (object, pose) on one core: 60 trials take about 6 min
confidence: 0.95
threads: 1                      # torch threads: 1 is fastest for the planners' small batches
