"""``python -m mp_planner.anchors``: :func:`mp_planner.anchors.cli.main`."""

from mp_planner.anchors.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
