"""Ego motion planning: the vehicle model and (to come) the chance-constrained MPC."""
