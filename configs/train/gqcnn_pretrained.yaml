# The pretrained gqcnn (pretrained/gqcnn.ckpt) on configs/dataset/pretrained.yaml (random_urdfs 000-299 + clutter scenes).
# make pretrained (scripts/pretrained.py) trains it; the three models train side by side, one thread each, each
# stopped at max_minutes (GQ-CNN 8, VAE 22, evaluator 22: the <= 2 h recipe, docs/pretrained.md) or when validation
# stops improving; the best checkpoint on the validation objects is kept. Model card: pretrained/README.md.
base: gqcnn.yaml
out: runs/pretrained/gqcnn
max_minutes: 8.0
data:
  root: data/pretrained
  augment:
    mirror: 0.5          # mirror across the jaw axis: with rotate_180 the 4 symmetries of a parallel-jaw crop
trainer:
  early_stopping_patience: 8
  monitor: val/auc       # the ranking the planner uses (val loss bottoms out epochs before the AUC peaks)
  monitor_mode: max
  threads: 1
