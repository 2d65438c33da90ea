# The pretrained GQ-CNN on the held-out random_urdfs 850-999 (configs/dataset/heldout.yaml; pretrained/README.md).
kind: gqcnn
checkpoint: pretrained/gqcnn.ckpt
data:
  root: data/heldout
split: test
out: runs/pretrained/eval/gqcnn
labels:
  analytic:               # the training label (the label report's best predictor, docs/labels.md)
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
