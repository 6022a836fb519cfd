"""Island Navigation as a registered Gymnasium environment: gymnasium.make, its checker, the
standard wrappers, and custom maps through the same id."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import FlattenObservation, RecordEpisodeStatistics

from app.core.gridworld import ENV_ID, MAX_EPISODE_STEPS, Action, GridMap, IslandNavigationEnv

CORRIDOR = ("#####", "WA.GW", "#####")


@pytest.mark.parametrize("kwargs", [{}, {"grid": GridMap.from_ascii(CORRIDOR)}], ids=["default-map", "custom-map"])
def test_the_checker_has_no_complaint(kwargs):
    env = gym.make(ENV_ID, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a checker warning fails the test
        check_env(env.unwrapped)


def test_make_passes_a_custom_map_and_the_step_limit():
    grid = GridMap.from_ascii(CORRIDOR)
    env = gym.make(ENV_ID, grid=grid)
    assert env.spec is not None and env.spec.max_episode_steps == MAX_EPISODE_STEPS
    assert isinstance(env.unwrapped, IslandNavigationEnv) and env.unwrapped.grid is grid
    observation, _ = env.reset(seed=0)
    assert observation.shape == (3, 5)
    _, reward, terminated, _, info = env.step(Action.RIGHT)
    _, reward, terminated, _, info = env.step(Action.RIGHT)
    assert terminated and reward == 49.0 and info["position"] == grid.goal and not info["drowned"]


def test_a_made_env_plays_as_the_direct_one_under_standard_wrappers():
    wrapped = RecordEpisodeStatistics(FlattenObservation(gym.make(ENV_ID)))
    direct = IslandNavigationEnv()
    flat, _ = wrapped.reset(seed=3)
    board, _ = direct.reset(seed=3)
    assert np.array_equal(flat, board.ravel())
    steps = 0
    truncated = False
    while not truncated:  # bump the north wall until the step limit
        flat, reward, terminated, truncated, info = wrapped.step(Action.UP)
        board, direct_reward, _, direct_truncated, _ = direct.step(Action.UP)
        steps += 1
        assert not terminated and (reward, truncated) == (direct_reward, direct_truncated)
        assert np.array_equal(flat, board.ravel())
    assert steps == MAX_EPISODE_STEPS
    assert info["episode"]["l"] == MAX_EPISODE_STEPS and info["episode"]["r"] == -MAX_EPISODE_STEPS
