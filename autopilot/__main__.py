import sys

from missions.processes.autopilot_main import main

sys.exit(main())
