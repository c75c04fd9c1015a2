import sys

from missions.processes.sitl_main import main

sys.exit(main())
