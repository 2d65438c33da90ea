"""GQ-CNN: the image grasp-quality network, its dataset reader, training and held-out evaluation.

Learned stage (planar): aligned depth crop + grasp depth -> P(success).
"""
