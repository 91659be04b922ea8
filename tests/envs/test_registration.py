"""The gymnasium ids work in a fresh interpreter, and importing envs stays light: no torch, no
torchrl, no process-wide multiprocessing setting (each check in its own interpreter)."""

from __future__ import annotations

import subprocess
import sys

import pytest

import envs
from mp_planner.gym_ids import ENV_IDS, SCENARIO_NAMES


def _fresh(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_the_core_lists_the_scenarios_of_the_env_package():
    assert SCENARIO_NAMES == envs.SCENARIOS and envs.ENV_IDS == ENV_IDS


@pytest.mark.parametrize("first", ["import mp_planner", "import envs", ""])
def test_every_id_makes_an_env_in_a_fresh_interpreter(first):
    prefix = "" if first else "envs:"  # gymnasium imports the module named before the colon
    out = _fresh(
        f"{first}\nimport gymnasium as gym\n"
        f"for env_id in {sorted(ENV_IDS.values())!r}:\n"
        f"    env = gym.make({prefix!r} + env_id)\n"
        "    env.reset(seed=0)\n"
        "    print(type(env.unwrapped).__name__, env.unwrapped.scenario)\n"
        "    env.close()\n"
    )
    assert sorted(out.split("\n")[:-1]) == sorted(f"DrivingEnv {n}" for n in SCENARIO_NAMES)


def test_importing_envs_leaves_highway_env_torch_torchrl_and_multiprocessing_alone():
    heavy = ("highway_env", "torch", "torchrl", "tensordict")
    out = _fresh(
        "import sys, multiprocessing\nimport envs\n"
        f"print(sorted(m for m in {heavy!r} if m in sys.modules))\n"
        "print(multiprocessing.get_start_method(allow_none=True))\n"
        "envs.make('merge')\n"  # the first env imports the simulator
        "same = envs.SCENARIOS == tuple(envs.SCENARIO_SPECS)\n"
        "print('highway_env' in sys.modules, envs.DT, same)\n"
    )
    assert out.split("\n")[:3] == ["[]", "None", "True 0.2 True"]
