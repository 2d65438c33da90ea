# The pretrained evaluator (pretrained/evaluator.ckpt) on configs/dataset/pretrained.yaml (random_urdfs 000-299 + clutter scenes).
# make pretrained (scripts/pretrained.py) trains it; the three models train side by side, one thread each, each
# stopped at max_minutes (GQ-CNN 8, VAE 22, evaluator 22: the <= 2 h recipe, docs/pretrained.md) or when validation
# stops improving; the best checkpoint on the validation objects is kept. Model card: pretrained/README.md.
base: evaluator.yaml
out: runs/pretrained/evaluator
data:
  root: data/pretrained
  label:                        # success: the dataset's own physics check (2 trials, floating hand; as 6-DoF
                                #   GraspNet / ACRONYM train theirs). v2 learned analytic/gfo_margin >= 1 (the VAE's
                                #   positives): held-out AUC vs physics 0.66 pooled / 0.70 per object (docs/sampler.md)
    rules: !replace             # in place of evaluator.yaml's rule, not beside it
      physics/success_rate: {">=": 0.5}
  repeats: 1                    # 4x more clouds than the default dataset: one pass per epoch
model:
  arch: grasp_frame             # v3: the cloud seen from the gripper (models/sixdof/grasp_frame.py); v2: pointnet2
  grasp_frame: {num_points: 128, point_mlp: [64, 128, 256], coarse_points: 64, coarse_mlp: [64, 128]}
max_minutes: 22.0               # in all: Lightning's Timer counts across resumes
trainer:
  threads: 1
  max_epochs: 40
  early_stopping_patience: 6
