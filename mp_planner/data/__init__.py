"""Prediction data: samples labelled from episodes, balancing, storage and the loader.

The builder that drives the simulator (:mod:`mp_planner.data.build`, behind
``python -m mp_planner.data build``) is kept apart: importing this package, the storage or the
loader never imports ``envs``, so training does not pull in highway-env.
"""
