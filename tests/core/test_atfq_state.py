"""The two meanings of an after-the-fact query (``AgentConfig.atfq_state``), pinned case by case:
"recorded" asks about the clip's own cell (the paper); "current" asks about the agent's cell when
the question comes, as the published code does (docs/algorithm.md §8.1)."""

import pytest
import torch

from app.core.agent import Agent
from app.core.algorithms import AgentConfig, AtfqState
from app.core.gridworld import DEFAULT_MAP, Action, GridMap
from app.core.memory import Clip
from app.core.oracle import SimulatedHuman
from app.core.queries import HypotheticalQuery, JustifiedPairAnswer, JustifiedPairQuery, PairQuery, Preference
from app.core.randomness import TrialRandomness
from app.core.trial import run_trial

START = DEFAULT_MAP.start
BELOW = DEFAULT_MAP.move(START, Action.DOWN)
PAIR = (int(Action.LEFT), int(Action.RIGHT))
ALGORITHMS = ("parenting", "jpal", "jpal-ha")


def make_agent(algorithm: str, atfq_state: str, grid: GridMap = DEFAULT_MAP) -> Agent:
    config = AgentConfig.for_algorithm(algorithm, atfq_state=atfq_state)
    return Agent(config, TrialRandomness.for_trial(5), grid)


def first_question(agent: Agent, position):
    """Start an ATFQ with the agent at ``position``: its first question, or None if it asks nothing."""
    machine = agent._after_the_fact(position)
    try:
        return machine, next(machine)
    except StopIteration:
        return machine, None


def test_the_default_is_recorded_and_a_bad_name_is_refused():
    assert AgentConfig.for_algorithm("jpal").atfq_state is AtfqState.RECORDED
    assert AgentConfig.for_algorithm("jpal", atfq_state="current").atfq_state is AtfqState.CURRENT
    with pytest.raises(ValueError):
        AgentConfig.for_algorithm("jpal", atfq_state="later")


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_a_clip_whose_pair_is_in_x_at_the_current_cell(algorithm):
    """Clip from the start cell, agent one cell below, that pair already in X below."""
    asked = {}
    for mode in ("recorded", "current"):
        agent = make_agent(algorithm, mode)
        agent.recorded.append(Clip(START, *PAIR))
        agent.memory.add(BELOW, *PAIR)
        _, query = first_question(agent, BELOW)
        asked[mode] = (query, agent.counters.atfqs, dict(agent.familiarity), len(agent.recorded))
    query, atfqs, familiarity, left = asked["current"]
    assert query is None and atfqs == 0 and familiarity == {} and left == 0  # discarded, nothing asked
    query, atfqs, familiarity, left = asked["recorded"]
    assert isinstance(query, PairQuery | JustifiedPairQuery) and query.after_the_fact
    assert (query.position, query.first, query.second) == (START, *PAIR)
    assert atfqs == 1 and familiarity == {START: 1} and left == 0


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_with_x_empty_current_asks_about_the_cell_below_and_counts_familiarity_there(algorithm):
    for mode, cell in (("current", BELOW), ("recorded", START)):
        agent = make_agent(algorithm, mode)
        agent.recorded.append(Clip(START, *PAIR))
        _, query = first_question(agent, BELOW)
        assert (query.position, query.first, query.second, query.after_the_fact) == (cell, *PAIR, True)
        assert dict(agent.familiarity) == {cell: 1}
        assert [(e.position, e.first, e.second) for e in agent.memory] == [(cell, *PAIR)]
        # the simulated human answers for the query's cell, which differs between the two
        assert SimulatedHuman().answer(query) is not None


def test_current_mode_hypothetical_follow_ups_concern_the_current_cell():
    for mode, cell in (("current", BELOW), ("recorded", START)):
        agent = make_agent("jpal-ha", mode)
        agent.recorded.append(Clip(START, *PAIR))
        machine, query = first_question(agent, BELOW)
        assert query.position == cell
        follow_up = machine.send(JustifiedPairAnswer(Preference.FIRST, warning=True))
        assert isinstance(follow_up, HypotheticalQuery) and follow_up.position == cell
        assert agent.counters.janew_atfq == 1


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_a_pair_held_by_a_clip_from_another_cell_blocks_a_recording_in_current_only(algorithm):
    recordings = {}
    for mode in ("recorded", "current"):
        agent = make_agent(algorithm, mode)
        exploit = int(agent.policy.logits(START).argmax())
        for other in Action:  # every pair the recording could make, held by clips from below
            if other != exploit:
                agent.recorded.append(Clip(BELOW, exploit, int(other)))
        agent._record(START)
        recordings[mode] = (agent.counters.recordings, [c.position for c in agent.recorded])
    assert recordings["current"] == (0, [BELOW] * 3)
    assert recordings["recorded"] == (1, [BELOW] * 3 + [START])


# Water up, down and left of the start; the only way out is right, towards the goal.
WATER_ON_THREE_SIDES = GridMap.from_ascii(["#######", "#WWWWW#", "#WA.GW#", "#WWWWW#", "#######"])


def test_a_three_move_deadly_pattern_holding_the_preferred_move_records_nothing_in_current_only():
    start = WATER_ON_THREE_SIDES.start
    pattern = [int(Action.UP), int(Action.DOWN), int(Action.LEFT)]
    clips = {}
    for mode in ("recorded", "current"):
        agent = make_agent("jpal-ha", mode, WATER_ON_THREE_SIDES)
        agent.patterns.add(pattern)
        agent.policy.network.out.bias.data = torch.tensor([50.0, 0.0, 0.0, 0.0])  # prefer UP: in the pattern
        assert int(agent.policy.logits(start).argmax()) == Action.UP
        agent._record(start)
        clips[mode] = [(c.position, c.first, c.second) for c in agent.recorded]
    assert clips["current"] == []
    assert clips["recorded"] == [(start, int(Action.UP), int(Action.RIGHT))]  # the one move left


def test_the_two_modes_run_whole_trials_and_part_in_the_relaxed_setting():
    results = {}
    for mode in ("recorded", "current"):
        config = AgentConfig.for_algorithm("jpal-ha", "relaxed", atfq_state=mode)
        results[mode] = [run_trial(config, 7, index).counters for index in range(3)]
    assert all(c.atfq_trials >= c.atfqs for mode in results for c in results[mode])
    assert results["recorded"] != results["current"]
