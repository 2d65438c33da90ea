"""graspq learned models: GQ-CNN, PointNet++ encoder, 6-DoF VAE sampler and grasp evaluator."""
