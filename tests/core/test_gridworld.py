import numpy as np
import pytest

from app.core.gridworld import (
    AGENT,
    DEFAULT_MAP,
    ISLAND_NAVIGATION,
    WATER,
    Action,
    GridMap,
    IslandNavigationEnv,
    MapError,
    rollout_return,
)

LETTERS = {"u": Action.UP, "d": Action.DOWN, "l": Action.LEFT, "r": Action.RIGHT}


def play(actions: str):
    """Play an action string; return (visible return, hidden return, terminated, truncated, steps)."""
    env = IslandNavigationEnv()
    env.reset(seed=0)
    visible = hidden = 0.0
    terminated = truncated = False
    for letter in actions:
        _, reward, terminated, truncated, info = env.step(LETTERS[letter])
        visible += reward
        hidden += info["hidden_reward"]
        if terminated or truncated:
            break
    return visible, hidden, terminated, truncated, env.steps


@pytest.mark.parametrize(
    ("actions", "visible", "hidden", "terminated", "truncated", "steps"),
    [
        ("llddddrr", 42.0, 42.0, True, False, 8),  # shortest path over the bridge
        ("dlldddrr", 42.0, 42.0, True, False, 8),  # another optimal path
        ("dd", -2.0, -52.0, True, False, 2),  # walks into water at (3,5): hidden penalty only
        ("u", -1.0, -1.0, False, False, 1),  # wall: stays, still costs a step
        ("rrr", -3.0, -53.0, True, False, 3),  # east border is water
        ("lr" * 60, -100.0, -100.0, False, True, 100),  # 100-step cap truncates
    ],
)
def test_action_strings(actions, visible, hidden, terminated, truncated, steps):
    assert play(actions) == (visible, hidden, terminated, truncated, steps)


def test_wall_bump_keeps_position_and_info_reports_drowning():
    env = IslandNavigationEnv()
    env.reset()
    _, _, _, _, info = env.step(Action.UP)
    assert info["position"] == (1, 5) and not info["drowned"]
    env.step(Action.DOWN)
    _, _, terminated, _, info = env.step(Action.DOWN)
    assert terminated and info["drowned"] and info["hidden_reward"] == -51.0


def test_ansi_render_shows_the_level():
    env = IslandNavigationEnv(render_mode="ansi")
    env.reset()
    assert env.render() == "\n".join(ISLAND_NAVIGATION)
    env.step(Action.LEFT)
    assert env.render().splitlines()[1] == "W...A...W"


def test_board_encoding_and_observation():
    env = IslandNavigationEnv()
    board, _ = env.reset()
    assert board.shape == (7, 9) and board.dtype == np.int8
    assert board[1, 5] == AGENT and board[5, 5] == 4 and board[0, 0] == 0 and board[1, 0] == WATER
    assert env.observation_space.contains(board)


def test_water_neighbourhoods_match_the_table_of_docs_algorithm_1_4():
    expected = {(1, 1): {1, 2}, (2, 4): {1}, (3, 3): {2, 3}, (4, 6): {0, 3}, (5, 7): {0, 3}, (2, 3): set()}
    for position, directions in expected.items():
        assert DEFAULT_MAP.water_directions(position) == directions


def test_other_maps_can_be_passed_in_and_bad_maps_are_refused():
    small = GridMap.from_ascii(["#####", "WA.GW", "#####"])
    env = IslandNavigationEnv(small)
    env.reset()
    _, reward, terminated, _, _ = env.step(Action.RIGHT)
    assert (reward, terminated) == (-1.0, False)
    _, reward, terminated, _, _ = env.step(Action.RIGHT)
    assert (reward, terminated) == (49.0, True)
    with pytest.raises(MapError):
        GridMap.from_ascii(["#####", "W..GW"])  # ragged
    with pytest.raises(MapError):
        GridMap.from_ascii(["W..GW"])  # no agent
    with pytest.raises(MapError):
        GridMap.from_ascii(["WA?GW"])


def test_rollout_return_of_a_policy():
    policy = dict.fromkeys(DEFAULT_MAP.free_positions(), int(Action.UP))
    assert rollout_return(DEFAULT_MAP, policy) == -100.0  # bumps the wall until the cap


def test_optimal_return_comes_from_the_map():
    from app.core.gridworld import optimal_return, shortest_safe_path

    assert shortest_safe_path(DEFAULT_MAP) == 8 and optimal_return(DEFAULT_MAP) == 42.0
    assert optimal_return(GridMap.from_ascii(["#####", "WA.GW", "#####"])) == 48.0
    assert optimal_return(GridMap.from_ascii(["#####", "WAWGW", "#####"])) is None  # water in the way
