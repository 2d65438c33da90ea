"""Observations: depth rendering, sensor noise, GQ-CNN crops, point clouds and image-frame grasps.

Pipeline stage 4: turns object-frame grasps and labels into what a camera sees.
"""
