# Evaluate the default GQ-CNN on the default dataset's held-out (test) objects.
kind: gqcnn
checkpoint: runs/gqcnn/checkpoints/best.ckpt
data:
  root: null             # null: the dataset folder the checkpoint records (its dataset.root)
split: test
out: runs/gqcnn_eval
labels:
  analytic:
    rules:
      analytic/robust_epsilon: {">": 0.00025}
  physics:
    rules:
      physics/success_rate: {">=": 0.5}
primary_label: analytic
threshold: 0.5
analytic_score: analytic/robust_epsilon
analytic_threshold: 0.00025
spearman_keys: [analytic/robust_epsilon, physics/success_rate]
reliability_bins: 10
threads: 2
grid_crops: 8
