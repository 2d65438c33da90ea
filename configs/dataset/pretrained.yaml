# Pretrained dataset: 300 pybullet_data random_urdfs objects (000-299; 850-999 are the held-out range) + 200 clutter
# scenes of them (pile, packed, and in a bin and a tray whose walls stay), each image with one real sensor's noise.
# About 49 min on 2 cores (--workers 2): the first step of the <= 2 h recipe (make pretrained, docs/pretrained.md).
# Every key is documented in dataset_gen/job/pipeline.py (DatasetConfig) and the modules it names.
base: default.yaml
name: pretrained
objects:
  name: pretrained
  sources:
    - kind: random_urdfs
      range: [0, 300]   # train/val/test split inside; 850-999 never enter training or tuning
analytic:
  gfo:
    noise:
      num_samples: 16   # stratified (a Latin hypercube): on random_urdfs 000-005 (947 grasps) margin >= 1 agrees with
                        # the former 40 plain samples on 94.7 % of the grasps (two 40-sample draws: 95.8 %), for 0.4x
                        # the analytic time (docs/pretrained.md)
physics_labels:
  max_grasps: 0         # the pybullet check on every valid grasp (the evaluator's label), as in the shipped models'
                        # dataset: 41,544 labelled grasps. The ninth run's evaluator was no better than with at most 80
                        # per object (19,120), but the recipe fits 2 h either way (docs/pretrained.md)
noise_mix: [structured_light, industrial, giga_dex]  # one sensor's noise per image: Primesense-like, PhoXi-like,
                                                      # GIGA / Dex-Net 2.0's (docs/observations.md)
cloud:
  clean_depth: true     # the clouds (the VAE's and the evaluator's training input) from the noise-free render; the
                        # GQ-CNN's images keep the sensor noise. VAEs trained on the noisy clouds planned worse: 69.7 /
                        # 73.2 % pile / packed GSR against 74.1 / 76.4 (two seeds each; experiments 2026-12-24)
scenes:                # stage 3: cluttered scenes of the labelled objects (docs/dataset.md, docs/scenes.md)
  count: 200
  objects_per_scene: 5
  kinds: [pile, packed, bin, tray]  # bin / tray: walls static in the physics; a grasp through a wall is a negative
  views_per_scene: 2
