"""Analytic grasp labels: contacts, wrench generators, force closure, epsilon, volume, robust labels.

Pipeline stage 2 (after sampling): pure numpy on contact points and normals in the object frame.
"""
