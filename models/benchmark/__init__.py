"""Benchmarks of the learned parts: sampler evaluation and closed-loop policy evaluation, with plots.

Evaluation stage: learned vs analytic vs physics, learned selection vs baselines.
"""
