import sys

from .vehicle_sim import main

sys.exit(main())
