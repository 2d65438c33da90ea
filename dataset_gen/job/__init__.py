"""The dataset job: per-object label and render stages, shards, manifest, resume, inspection.

Pipeline stage 5: runs stages 1-4 over an object set and writes the image and cloud datasets.
"""
