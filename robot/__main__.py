"""python -m robot: the robot node. Small batches (robot.config.SMALL_BATCH) run the kernels
uncompiled (no numba in memory); large ones compile them. Both give identical results."""

import os
import sys


def _batch_size(argv: list[str]) -> int:
    for i, a in enumerate(argv):
        text = a.split("=", 1)[1] if a.startswith("--ids=") else (
            argv[i + 1] if a == "--ids" and i + 1 < len(argv) else None)
        if text is not None:
            try:
                return sum(int(b) - int(a) + 1 if "-" in p else 1
                           for p in text.split(",") for a, _, b in [p.partition("-")])
            except ValueError:
                return 1
    return 1


from robot.config import SMALL_BATCH  # noqa: E402  (imports no kernel)

if "SWARMEVO_JIT" not in os.environ and _batch_size(sys.argv[1:]) < SMALL_BATCH:
    os.environ["SWARMEVO_JIT"] = "0"

from robot.node import main  # noqa: E402

sys.exit(main())
