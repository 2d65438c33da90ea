# The pretrained vae (pretrained/vae.ckpt) on configs/dataset/pretrained.yaml (random_urdfs 000-299 + clutter scenes).
# make pretrained (scripts/pretrained.py) trains it; the three models train side by side, one thread each, each
# stopped at max_minutes (GQ-CNN 8, VAE 22, evaluator 22: the <= 2 h recipe, docs/pretrained.md) or when validation
# stops improving; the best checkpoint on the validation objects is kept. Model card: pretrained/README.md.
base: vae.yaml
out: runs/pretrained/vae
data:
  root: data/pretrained            # python -m dataset_gen output
  repeats: 1                    # 4x more clouds than the default dataset: one pass per epoch
max_minutes: 22.0
trainer:
  threads: 1
  max_epochs: 40
  early_stopping_patience: 6
