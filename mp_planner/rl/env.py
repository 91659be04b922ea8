"""The learned planner's environment: a :class:`envs.DrivingEnv` with a vector observation, the
action a driving-RL user would pick, and a reward of progress, safety and comfort.

**Action.** ``"acceleration"`` (the default): one number in [-1, 1], the longitudinal
acceleration as a share of the simulator's ±5 m/s²; the steering follows the route by the same
pure-pursuit controller the ``idm`` ego uses, as highway-env's own intersection agents follow
their routes. What a crossing needs decided is when to go and how fast, not where the lane
is; a policy that must also learn to keep its lane spends its samples on that first.
``"raw"``: the simulator's own [acceleration, steering] in [-1, 1]², measured against it. In
both, braking stops at standstill (the command never reverses the ego, as ``idm``'s).

**Reward** per policy step (:class:`RewardConfig`): progress along the route the episode
started with, ``progress`` per step at the route's reference speed (so about 1 a step when
driving at it); minus ``comfort`` · (acceleration / max)²; at the end, ``success`` for a
success (the table's definitions: :mod:`envs.success`) and − ``collision`` for a collision
or leaving the road.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mp_planner.observation import route_from_observation
from mp_planner.planning.tracking import pure_pursuit_steering
from mp_planner.rl.features import ObservationEncoder, feature_count
from mp_planner.types import POSITION, Dynamics, Feature

ACTIONS = ("acceleration", "raw")
"""The action spaces :class:`RlEnv` offers (module docstring)."""


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the reward (module docstring); all ≥ 0."""

    progress: float = 1.0
    comfort: float = 0.1
    success: float = 10.0
    collision: float = 20.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"reward weight {name} must be finite and >= 0, got {value!r}")


def action_size(action: str) -> int:
    """Entries of an action of kind ``action``; ValueError naming the known kinds."""
    if action not in ACTIONS:
        raise ValueError(f"unknown action {action!r}; choose one of {', '.join(ACTIONS)}")
    return 1 if action == "acceleration" else 2


def env_action(
    action: str, command: np.ndarray, observation: dict, dynamics: Dynamics
) -> np.ndarray:
    """The DrivingEnv action [2] of a learned policy's ``command`` (1 or 2 values in [-1, 1],
    clipped) at ``observation``: route-following steering for ``"acceleration"``; in both, no
    braking past standstill within the step."""
    command = np.clip(np.asarray(command, dtype=np.float64).reshape(-1), -1.0, 1.0)
    if len(command) != action_size(action):
        raise ValueError(f"a {action!r} action has {action_size(action)} values, got {command}")
    ego = observation["ego"].astype(np.float64)
    speed = float(ego[Feature.SPEED])
    acc = max(command[0] * dynamics.max_acceleration, -speed / dynamics.dt)
    if action == "raw":
        steer = command[1] * dynamics.max_steering
    else:
        steer = pure_pursuit_steering(
            route_from_observation(observation).points,
            ego[POSITION],
            float(ego[Feature.HEADING]),
            speed,
            length=float(ego[Feature.LENGTH]),
        )  # the look-ahead of ``idm``'s steering: tracking's defaults
    return dynamics.normalized(acc, steer)


def step_reward(
    reward: RewardConfig,
    progress: float,
    reference_speed: float,
    acceleration: float,
    dynamics: Dynamics,
    outcome: str,
) -> float:
    """One step's reward: ``progress`` metres along the route this step, at the route's
    ``reference_speed`` (m/s) now, with ``acceleration`` (m/s²), ending in ``outcome``
    (DrivingEnv's ``info["outcome"]``)."""
    pace = max(reference_speed, 1.0) * dynamics.dt  # metres a step at the reference speed
    value = reward.progress * progress / pace
    value -= reward.comfort * (acceleration / dynamics.max_acceleration) ** 2
    if outcome == "success":
        value += reward.success
    elif outcome in ("collision", "off_road"):
        value -= reward.collision
    return float(value)


class RlEnv(gym.Wrapper):
    """A DrivingEnv (or a wrapper of one, e.g. :class:`envs.seeded.SeededEpisodes`) as the
    learned planner sees it: Box observation [:func:`~mp_planner.rl.features.feature_count`],
    Box action [1] or [2] in [-1, 1], :func:`step_reward`; ``info`` keeps ``success``,
    ``crashed`` (a collision or off the road) and ``route_progress``.

    Args:
        env: the DrivingEnv (``ego_driver="policy"``).
        action: one of :data:`ACTIONS`.
        reward: :class:`RewardConfig`.
        observation: one of :data:`~mp_planner.rl.features.OBSERVATIONS`.
    """

    def __init__(
        self,
        env: gym.Env,
        action: str = "acceleration",
        reward: RewardConfig | None = None,
        observation: str = "nearest",
    ):
        super().__init__(env)
        self.action_kind = action
        self.encoder = ObservationEncoder(observation)
        self.reward_config = reward or RewardConfig()
        self.dynamics: Dynamics = env.unwrapped.dynamics
        self.action_space = spaces.Box(-1.0, 1.0, shape=(action_size(action),), dtype=np.float32)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(feature_count(observation),), dtype=np.float32
        )
        self._observation: dict | None = None
        self._progress = 0.0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._observation, self._progress = obs, float(info["route_progress"])
        self.encoder.reset(obs, self.env.unwrapped.road_map)
        return self.encoder(obs), self._info(info)

    def step(self, action):
        if self._observation is None:
            raise RuntimeError("RlEnv.step called before reset()")
        act = env_action(self.action_kind, action, self._observation, self.dynamics)
        reference = float(self._observation["route"][0, 2])
        obs, _, terminated, truncated, info = self.env.step(act)
        progress = float(info["route_progress"]) - self._progress
        self._observation, self._progress = obs, float(info["route_progress"])
        acceleration = float(act[0]) * self.dynamics.max_acceleration
        value = step_reward(
            self.reward_config, progress, reference, acceleration, self.dynamics, info["outcome"]
        )
        return self.encoder(obs), value, terminated, truncated, self._info(info)

    @staticmethod
    def _info(info: dict) -> dict:
        # numpy scalars: TorchRL's info-dict reader reads their dtype
        return {
            "success": np.bool_(info["success"]),
            "crashed": np.bool_(info["crashed"] or not info["on_road"]),
            "route_progress": np.float32(info["route_progress"]),
        }
