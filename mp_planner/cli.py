"""argparse value types shared by the command-line entry points; each names the bad value.

A value that fails one of these makes argparse print the message and exit with code 2.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math


def _whole(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def positive_int(text: str) -> int:
    """An integer >= 1."""
    value = _whole(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def non_negative_int(text: str) -> int:
    """An integer >= 0 (seeds, counts that may be zero)."""
    value = _whole(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _finite(text: str, zero_allowed: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and (value > 0 or (zero_allowed and value == 0))):
        bound = ">= 0" if zero_allowed else "> 0"
        raise argparse.ArgumentTypeError(f"must be a finite number {bound}, got {text}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (durations, rates)."""
    return _finite(text, zero_allowed=False)


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (weight decay, ...)."""
    return _finite(text, zero_allowed=True)


def metre_pair(text: str) -> tuple[float, float]:
    """Two finite numbers ``X,Y`` (an offset in metres)."""
    parts = text.split(",")
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        values = ()
    if len(values) != 2 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected two finite numbers X,Y, got {text!r}")
    return values


def comma_names(text: str, known, kind: str, everything: str | None = None) -> list[str]:
    """Comma-separated names, each one of ``known`` (``everything``, e.g. "all": every one).

    Use as ``type=lambda t: comma_names(t, KNOWN, "metric")`` (see :func:`scenario_names`).
    """
    if everything is not None and text == everything:
        return list(known)
    names = [t.strip() for t in text.split(",")]
    for i, name in enumerate(names):
        if name not in known:
            also = f" or {everything!r}" if everything else ""
            raise argparse.ArgumentTypeError(
                f"unknown {kind} {name!r}; choose from {', '.join(known)}{also}"
            )
        if name in names[:i]:
            raise argparse.ArgumentTypeError(f"{kind} {name!r} is given twice in {text!r}")
    return names


def scenario_names(text: str) -> list[str]:
    """Comma-separated scenario names, or 'all'."""
    import envs  # here, not at the top: envs imports highway-env

    return comma_names(text, envs.SCENARIOS, "scenario", everything="all")


def json_object(text: str) -> dict:
    """A JSON object, e.g. highway-env config overrides."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"not valid JSON ({err}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


class Once(argparse.Action):
    """``action=Once``: stores the value like the default action, but the option given twice
    is an error (argparse would let the later silently win)."""

    def __call__(self, parser, namespace, values, option_string=None):
        given = namespace.__dict__.setdefault("_given_once", set())
        if self.dest in given:
            parser.error(
                f"argument {option_string}: given twice; give it once "
                "(a comma-separated list where it takes several)"
            )
        given.add(self.dest)
        setattr(namespace, self.dest, values)


def missing_extra(module: str, extra: str) -> str | None:
    """None when ``module`` imports; else one line naming the optional extra that installs it
    (e.g. ``missing_extra("ray", "distributed")``)."""
    try:
        importlib.import_module(module)
    except ImportError:
        return (
            f"the {extra!r} extra is not installed (no module named {module!r}): "
            f"pip install -e '.[{extra}]'"
        )
    return None
