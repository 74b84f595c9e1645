import sys

from swarmevo.cli import main

sys.exit(main())
