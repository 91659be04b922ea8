"""Ego policies, one registry by name; each runs in a DrivingEnv loop or a TorchRL collector."""

from __future__ import annotations

from policies import idm, mpc, reference, rl  # noqa: F401  (registers the policies)
from policies.base import (
    POLICIES,
    Observation,
    Policy,
    PolicySpec,
    make_policy,
    parse_policy_spec,
    register_policy,
)

__all__ = [
    "POLICIES",
    "CollectorPolicy",
    "Observation",
    "Policy",
    "PolicySpec",
    "make_policy",
    "parse_policy_spec",
    "register_policy",
]


def __getattr__(name: str):
    # CollectorPolicy needs tensordict (seconds to import): loaded when first asked for, so
    # that a rollout worker driving idm or an MPC never pays for it
    if name == "CollectorPolicy":
        from policies.torchrl_policy import CollectorPolicy

        return CollectorPolicy
    raise AttributeError(f"module 'policies' has no attribute {name!r}")
