"""Physics check: a parallel-jaw hand in pybullet closes, lifts and shakes an object.

Pipeline stage 3 (labels): the simulated counterpart of the analytic labels, per grasp in the object frame.
"""

from dataset_gen.sim.quiet import quiet_fds

with quiet_fds():  # pybullet prints its build time to fd 1 when first imported
    import pybullet  # noqa: F401
