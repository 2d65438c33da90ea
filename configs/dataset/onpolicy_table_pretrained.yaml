# On-policy grasps labelled as the closed-loop benchmarks execute them: the first-stage planner's own candidates on
# every third of the pretrained dataset's train and val views (make pretrained's optional onpolicy step), in table mode
# (the object resting in the view's stable pose on the table) with faithful shapes, the dataset's noise model
# otherwise (docs/sampler.md, "Table-mode labels", "The execution label").
# python -m models.sixdof.onpolicy --config configs/dataset/onpolicy_table_pretrained.yaml
base: onpolicy_pretrained.yaml
out: data/onpolicy_table
evaluator_checkpoint: runs/pretrained/evaluator/checkpoints/best.ckpt  # the first stage (make pretrained passes it)
view_stride: 3                  # every third view of each object: a third of the mining time (docs/pretrained.md)
physics:                        # over the dataset's protocol (floating hand, legacy shapes)
  mode: table
  decomposition: {max_outside: 0.002}
