import sys

from mp_planner.rollout.cli import main

sys.exit(main())
