"""The thread count of numpy's bundled OpenBLAS (no ROS here).

The numpy update (:mod:`crm_agent.dqn_numpy`) multiplies matrices of a few hundred rows:
OpenBLAS's default of one thread per core makes them several times slower on a shared machine
(threads spin and wait on each other), so the learner uses as many BLAS threads as torch threads.
numpy has no API for it; OpenBLAS exports a setter, found here by name.
"""

from __future__ import annotations

import ctypes
import glob
import os

import numpy as np


def set_blas_threads(threads: int) -> bool:
    """Set the thread count of numpy's bundled OpenBLAS (True if it was found)."""
    libs = glob.glob(os.path.join(os.path.dirname(np.__file__) + '.libs', '*openblas*.so*'))
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in ('scipy_openblas_set_num_threads64_', 'openblas_set_num_threads64_',
                     'openblas_set_num_threads'):
            setter = getattr(lib, name, None)
            if setter is not None:
                setter(ctypes.c_int(max(1, int(threads))))
                return True
    return False
