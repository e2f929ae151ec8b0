"""Orbit Teleop: whole-body control of a floating humanoid through centroidal momentum conservation.

Numeric libraries run single-threaded (unless the environment says otherwise): the problems are small, and a
fixed thread count keeps floating-point results, and so `replay --verify`, reproducible. This must be set before
numpy loads, which is why it lives here. MuJoCo renders offscreen through EGL (CPU llvmpipe without a GPU) unless
MUJOCO_GL says otherwise; it reads that when it is first imported.
"""

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
os.environ.setdefault("MUJOCO_GL", "egl")
