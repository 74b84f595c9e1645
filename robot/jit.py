"""The compiled form of the robot kernels, made on demand.

Every kernel (controller.act, the task rewards, medea.advance and medea.hear) is plain Python
over sequences. A batch made with compiled=False runs them as they are, on Python lists: no
numba in the process (~50 MB less, which matters for a process per robot). A compiled batch
runs the same functions compiled by numba on arrays (shared/jit.py), cached on disk. Each kernel
calls nothing outside its own file, so a change to a kernel is a change to the file numba's cache
checks.
"""

from collections.abc import Callable

_made: dict[Callable, Callable] = {}


def compiled(kernel: Callable) -> Callable:
    """`kernel` compiled by numba (imported on the first call)."""
    made = _made.get(kernel)
    if made is None:
        from swarmevo.shared import jit

        made = _made[kernel] = jit.kernel(kernel)
    return made
