import sys

from comms.node import main

sys.exit(main())
