"""Grasp planning on a depth image: candidate samplers, CEM, and the GraspPlanner API.

Inference stage: depth + intrinsics -> ranked grasps (planar GQ-CNN or 6-DoF sampler).
"""
