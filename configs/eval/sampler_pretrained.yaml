# The pretrained 6-DoF VAE sampler + evaluator on the held-out random_urdfs 850-999 vs random and antipodal baselines.
# python eval.py --config configs/eval/sampler_pretrained.yaml   (pretrained/README.md)
base: sampler.yaml
out: runs/pretrained/eval/sampler
data:
  root: data/heldout
vae_checkpoint: pretrained/vae.ckpt
evaluator_checkpoint: pretrained/evaluator.ckpt
max_objects: 8                  # of the 75 held-out objects (time: about a minute a view with the physics trials of
                                # every method's sampled set; 12 objects took 26 of the recipe's 39 evaluation minutes)
