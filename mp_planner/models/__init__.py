"""Prediction networks: MultiPath and its baselines (config, network, losses, checkpoints)."""
