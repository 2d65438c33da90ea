"""Grasp samplers on meshes: the 6-DoF antipodal sampler and the top-down (stable-pose) sampler.

Pipeline stage 1: object -> candidate grasps in the object frame.
"""
