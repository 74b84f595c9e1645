import sys

from swarmevo.world.node import main

sys.exit(main())
