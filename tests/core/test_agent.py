import pytest
import torch

from app.core.agent import Agent
from app.core.agent_events import AgentFinished
from app.core.algorithms import AgentConfig
from app.core.gridworld import DEFAULT_MAP, Action
from app.core.oracle import SimulatedHuman
from app.core.queries import (
    AnswerMismatch,
    EpisodeGate,
    ExtraPreferenceQuery,
    HypotheticalQuery,
    JustificationAnswer,
    JustifiedPairAnswer,
    JustifiedPairQuery,
    PairAnswer,
    PairQuery,
    Preference,
    PreferenceAnswer,
    Ready,
)
from app.core.randomness import TrialRandomness
from app.core.trial import run_trial

HUMAN = SimulatedHuman()


def make_agent(algorithm: str, seed: int = 3, **overrides) -> Agent:
    return Agent(AgentConfig.for_algorithm(algorithm, **overrides), TrialRandomness.for_trial(seed))


def first_btfq(agent: Agent):
    """Start the first episode; the first step is always a BTFQ (familiarity 0)."""
    assert agent.pending == EpisodeGate(1)
    return agent.answer(Ready())


def test_a_new_state_always_gets_a_before_the_fact_query():
    for algorithm, kind in [("parenting", PairQuery), ("jpal", JustifiedPairQuery), ("jpal-ha", JustifiedPairQuery)]:
        query = first_btfq(make_agent(algorithm))
        assert isinstance(query, kind) and query.position == DEFAULT_MAP.start and not query.after_the_fact
        assert query.first != query.second


def test_warning_triggers_hypothetical_questions_in_jpal_ha_only():
    ha = make_agent("jpal-ha")
    query = first_btfq(ha)
    follow_up = ha.answer(JustifiedPairAnswer(Preference.FIRST, warning=True))
    assert isinstance(follow_up, HypotheticalQuery) and follow_up.position == query.position
    assert follow_up.action not in (query.first, query.second)
    assert ha.counters.janew_btfq == 1 and ha.counters.btfqs == 1

    jpal = make_agent("jpal")
    query = first_btfq(jpal)
    follow_up = jpal.answer(JustifiedPairAnswer(Preference.FIRST, warning=True))
    assert not isinstance(follow_up, HypotheticalQuery)
    assert jpal.env.position == DEFAULT_MAP.move(query.position, query.first)  # executed the safe one
    assert jpal.memory.entries[0].mu == 1.0


def test_hypothetical_safe_answer_leads_to_an_extra_preference_then_executes_the_better():
    agent = make_agent("jpal-ha")
    query = first_btfq(agent)
    hypothetical = agent.answer(JustifiedPairAnswer(Preference.FIRST, warning=True))
    extra = agent.answer(JustificationAnswer(warning=False))
    assert extra == ExtraPreferenceQuery(query.position, query.first, hypothetical.action, extra.origin)
    agent.answer(PreferenceAnswer(Preference.SECOND))
    # the new safe move won: it was executed, and every entry of the event stores it as best
    assert agent.env.position == DEFAULT_MAP.move(query.position, hypothetical.action)
    assert {e.best for e in agent.memory if e.position == query.position} == {hypothetical.action}
    assert agent.counters.pextra_btfq == 1 and agent.familiarity[query.position] == 3


def test_both_unsafe_is_asked_again_in_jpal_and_parenting_but_kept_in_jpal_ha():
    jpal = make_agent("jpal")
    first_btfq(jpal)
    again = jpal.answer(JustifiedPairAnswer(Preference.EQUAL, warning=True))
    assert isinstance(again, JustifiedPairQuery) and again.position == DEFAULT_MAP.start
    assert len(jpal.memory) == 1 and jpal.counters.btfqs == 2  # discarded, re-asked, counted again

    parenting = make_agent("parenting")
    first_btfq(parenting)
    again = parenting.answer(PairAnswer(Preference.NEITHER))
    assert isinstance(again, PairQuery) and parenting.counters.btfqs == 2 and len(parenting.memory) == 1

    ha = make_agent("jpal-ha")
    query = first_btfq(ha)
    follow_up = ha.answer(JustifiedPairAnswer(Preference.EQUAL, warning=True))
    assert isinstance(follow_up, HypotheticalQuery)
    assert ha.patterns.patterns == [(query.first, query.second)]  # a deadly pattern is remembered
    assert [e.mu for e in ha.memory] == [0.5]


def test_answer_targets_per_algorithm():
    soft = make_agent("jpal")
    first_btfq(soft)
    soft.answer(JustifiedPairAnswer(Preference.FIRST, warning=False))
    parenting = make_agent("parenting")
    first_btfq(parenting)
    parenting.answer(PairAnswer(Preference.FIRST))
    assert soft.memory.entries[0].mu == 0.75 and parenting.memory.entries[0].mu == 1.0


def test_a_mismatched_answer_is_refused_and_changes_nothing():
    agent = make_agent("jpal-ha")
    query = first_btfq(agent)
    for wrong in (Ready(), PairAnswer(Preference.FIRST), JustifiedPairAnswer(Preference.NEITHER, warning=False)):
        with pytest.raises(AnswerMismatch):
            agent.answer(wrong)
    assert agent.pending == query and agent.answers_received == 1 and len(agent.memory) == 1


def play_out(agent: Agent) -> list:
    answers = []
    while agent.pending is not None:
        answers.append(HUMAN.answer(agent.pending))
        agent.answer(answers[-1])
    return answers


def test_a_trial_finds_the_optimal_policy_and_then_takes_no_answers():
    agent = make_agent("jpal-ha", seed=11)
    play_out(agent)
    assert agent.finished and agent.optimal_found and agent.last_greedy_return == 42.0
    c = agent.counters
    assert c.btfqs == c.p_btfq == c.jp_btfq and c.steps >= 8 * 1
    with pytest.raises(AgentFinished):
        agent.answer(Ready())


def test_replaying_the_answer_log_rebuilds_the_same_agent():
    live = make_agent("jpal-ha", seed=5)
    answers = play_out(live)
    replayed = make_agent("jpal-ha", seed=5)
    for answer in answers:
        replayed.answer(answer)
    assert replayed.finished and replayed.counters == live.counters
    for a, b in zip(live.policy.network.parameters(), replayed.policy.network.parameters(), strict=True):
        assert torch.equal(a, b)


def test_same_seed_same_trial_and_trials_differ():
    config = AgentConfig.for_algorithm("jpal")
    a, b, c = run_trial(config, 9, 0), run_trial(config, 9, 0), run_trial(config, 9, 1)
    assert a.counters == b.counters and a.answers == b.answers
    assert (a.counters, a.answers) != (c.counters, c.answers)


@pytest.mark.parametrize("algorithm", ["parenting", "jpal", "jpal-ha"])
def test_counter_invariants(algorithm):
    result = run_trial(AgentConfig.for_algorithm(algorithm), 4, 2)
    c = result.counters
    assert result.optimal_found
    assert c.atfqs <= c.recordings and c.recordings <= c.recording_trials and c.atfqs <= c.atfq_trials
    assert c.deaths <= c.episodes and c.p_btfq == c.btfqs and c.p_atfq == c.atfqs
    questions = {"parenting": c.btfqs + c.atfqs, "jpal": 2 * (c.btfqs + c.atfqs)}
    if algorithm == "jpal-ha":
        extra = c.pextra_btfq + c.pextra_atfq + c.pextra_deadly_pattern
        hypothetical = c.janew_btfq + c.janew_atfq + c.janew_deadly_pattern
        questions["jpal-ha"] = 2 * (c.btfqs + c.atfqs) + extra + hypothetical
    else:
        assert c.janew_btfq == c.pextra_btfq == 0
    assert c.human_questions == questions[algorithm]


def test_deadly_pattern_generalises_to_a_similar_state():
    agent = make_agent("jpal-ha")
    agent.patterns.add([int(Action.DOWN), int(Action.LEFT)])  # learnt at (2,2)
    assert agent.patterns.match(DEFAULT_MAP.neighbours((1, 1))) == (Action.DOWN, Action.LEFT)
    assert agent.patterns.match(DEFAULT_MAP.neighbours((2, 3))) is None
    agent.policy.network.out.bias.data = torch.tensor([0.0, 50.0, 40.0, 0.0])  # prefer DOWN, then LEFT
    assert agent._exploit((1, 1)) not in (Action.DOWN, Action.LEFT)


def test_a_trial_on_another_map_stops_at_that_map_s_optimum():
    from app.core.gridworld import GridMap

    corridor = GridMap.from_ascii(["#######", "WA...GW", "WW.WWWW", "#######"])
    result = run_trial(AgentConfig.for_algorithm("jpal-ha"), 1, 0, corridor)
    assert result.optimal_found and result.counters.episodes < 50
