"""6-DoF GraspNet-style sampler: PointNet++ encoder, VAE grasp sampler, grasp evaluator, refinement.

Learned stage (6-DoF): partial point cloud -> grasp poses in the camera frame, scored.
"""
