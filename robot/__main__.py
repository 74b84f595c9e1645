"""python -m robot: the robot node (robot/node.py)."""

import sys

from robot.node import main

sys.exit(main())
