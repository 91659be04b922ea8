"""``python -m mp_planner.rl``: :func:`mp_planner.rl.cli.main`."""

from mp_planner.rl.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
