"""Optional compilation of the robot kernels.

numba costs ~50 MB of memory per process, too much for a one-robot process; with
SWARMEVO_JIT=0 in the environment (before robot modules are imported) the kernels run as plain
Python. They use only math.* functions and sequential float arithmetic, so both paths give
bit-identical results (tested).
"""

import os

ENABLED = os.environ.get("SWARMEVO_JIT", "1") != "0"

if ENABLED:
    from numba import njit

    def jit(f):
        return njit(cache=True)(f)
else:

    def jit(f):
        f.py_func = f
        return f
