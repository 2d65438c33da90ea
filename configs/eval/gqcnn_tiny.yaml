# Evaluate the tiny GQ-CNN on the tiny dataset's held-out (test) objects.
kind: gqcnn
checkpoint: runs/gqcnn_tiny/checkpoints/best.ckpt
data:
  root: null             # null: the dataset folder the checkpoint records (its dataset.root)
split: test
out: runs/gqcnn_tiny_eval
labels:
  analytic:               # the training label
    rules:
      analytic/gfo_margin: {">=": 1.0}
  physics:
    rules:
      physics/success_rate: {">=": 0.5}
primary_label: analytic
threshold: 0.5
analytic_score: analytic/gfo_margin
analytic_threshold: 1.0
spearman_keys: [analytic/gfo_margin, analytic/robust_epsilon, physics/success_rate]
reliability_bins: 10
threads: 2
grid_crops: 8
