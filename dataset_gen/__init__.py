"""graspq dataset generation: objects, gripper, grasps, analytic and physics labels, renders, datasets."""

__version__ = "0.1.0"
