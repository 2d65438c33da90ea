"""graspq learned models: GQ-CNN, PointNet++ encoder, 6-DoF VAE sampler and grasp evaluator, planners, benchmarks.

The learning half of the pipeline: train.py / eval.py / predict.py consume the dataset_gen output through here.
"""

import os as _os

# OpenMP threads that spin while waiting collapse when another process shares the cores (a 2-thread GQ-CNN
# training step measured 1,100 ms instead of 52 ms on a loaded 2-core machine). Sleeping waiters cost little on
# an idle machine. Must be set before torch is first imported; an explicit OMP_WAIT_POLICY wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
