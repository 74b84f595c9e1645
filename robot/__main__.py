"""python -m swarmevo.robot: the robot node (robot/node.py)."""

import sys

from swarmevo.robot.node import main

sys.exit(main())
