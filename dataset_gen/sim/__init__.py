"""Physics check: a parallel-jaw hand in pybullet closes, lifts and shakes an object.

Pipeline stage 3 (labels): the simulated counterpart of the analytic labels, per grasp in the object frame.
"""
