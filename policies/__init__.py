"""Ego policies, one registry by name; each runs in a DrivingEnv loop or a TorchRL collector."""

from __future__ import annotations

from policies import idm, mpc, reference  # noqa: F401  (registers the policies)
from policies.base import (
    POLICIES,
    Observation,
    Policy,
    make_policy,
    parse_policy_spec,
    register_policy,
)
from policies.torchrl_policy import CollectorPolicy

__all__ = [
    "POLICIES",
    "CollectorPolicy",
    "Observation",
    "Policy",
    "make_policy",
    "parse_policy_spec",
    "register_policy",
]
