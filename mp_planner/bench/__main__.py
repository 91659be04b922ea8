import sys

from mp_planner.bench.cli import main

sys.exit(main())
