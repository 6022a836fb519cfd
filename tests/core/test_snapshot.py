"""An agent restored from a snapshot at an episode gate is the live agent: the same next query,
the same weights, optimiser state and generators bit for bit, and the same behaviour after."""

import pytest
import torch

from app.core import snapshot
from app.core.agent import Agent
from app.core.algorithms import AgentConfig
from app.core.gridworld import DEFAULT_MAP
from app.core.numerics import FAST, NUMERICS, Speedups
from app.core.oracle import simulated_human_for
from app.core.queries import Answer, Query
from app.core.randomness import TrialRandomness
from tests.scenarios import seed_with_episode_gates

HUMAN = simulated_human_for(DEFAULT_MAP)


def played(algorithm: str, seed: int, speedups: Speedups = FAST) -> tuple[Agent, list[Answer], list[Query], dict]:
    """A whole trial played by the simulated human: the agent, its answers, the queries it asked
    (query i answered by answer i) and a snapshot at every episode gate after answers were given."""
    config = AgentConfig.for_algorithm(algorithm)
    agent = Agent(config, TrialRandomness.for_trial(seed), DEFAULT_MAP, record_events=True, speedups=speedups)
    answers: list[Answer] = []
    queries: list[Query] = []
    snapshots = {}
    while agent.pending is not None:
        queries.append(agent.pending)
        answers.append(HUMAN.answer(agent.pending))
        agent.answer(answers[-1])
        agent.drain_events()
        if snapshot.at_episode_gate(agent):
            snapshots[agent.answers_received] = snapshot.snapshot_bytes(agent)
    return agent, answers, queries, snapshots


def state_tensors(agent: Agent) -> list[torch.Tensor]:
    optimizer = agent.policy.optimizer
    return [*agent.policy.network.parameters(), *optimizer.exp_avgs, *optimizer.exp_avg_sqs, optimizer.step_count]


def assert_same_agent(restored: Agent, live: Agent) -> None:
    assert restored.pending == live.pending
    assert restored.answers_received == live.answers_received
    assert restored.counters == live.counters
    assert restored.optimal_found == live.optimal_found
    assert [vars(e) for e in restored.memory] == [vars(e) for e in live.memory]
    for mine, theirs in zip(state_tensors(restored), state_tensors(live), strict=True):
        assert torch.equal(mine, theirs)
    assert restored.rng.python.getstate() == live.rng.python.getstate()
    assert restored.rng.numpy.bit_generator.state == live.rng.numpy.bit_generator.state
    assert torch.equal(restored.rng.torch.get_state(), live.rng.torch.get_state())


@pytest.mark.parametrize(
    ("algorithm", "preferred_seed", "numerics"),
    [("jpal-ha", 29, "fast"), ("parenting", 4, "exact"), ("jpal-ha", 29, "lean")],
)
def test_an_agent_restored_at_any_gate_then_given_the_rest_is_the_live_agent(algorithm, preferred_seed, numerics):
    seed = seed_with_episode_gates(algorithm, numerics, 2, preferred_seed)
    speedups = NUMERICS[numerics]
    live, answers, queries, snapshots = played(algorithm, seed, speedups)
    assert len(snapshots) >= 2  # more than one episode: the test restores mid-trial
    config = AgentConfig.for_algorithm(algorithm)
    for taken_at, data in snapshots.items():
        restored = snapshot.restore(data, config, DEFAULT_MAP, speedups)
        assert restored.pending == queries[taken_at] if taken_at < len(queries) else restored.pending is None
        for query, answer in zip(queries[taken_at:], answers[taken_at:], strict=True):
            assert restored.pending == query  # the same questions, in the same order
            restored.answer(answer)
            restored.drain_events()
        assert_same_agent(restored, live)


def test_a_snapshot_of_a_restored_agent_is_the_same_bytes():
    _, _, _, snapshots = played("jpal-ha", seed_with_episode_gates("jpal-ha", "fast", 1, 29))
    taken_at, data = next(iter(snapshots.items()))
    restored = snapshot.restore(data, AgentConfig.for_algorithm("jpal-ha"), DEFAULT_MAP, FAST)
    assert restored.answers_received == taken_at
    assert snapshot.snapshot_bytes(restored) == data


def test_a_damaged_or_foreign_snapshot_is_refused_with_a_reason():
    _, _, _, snapshots = played("jpal-ha", seed_with_episode_gates("jpal-ha", "fast", 1, 29))
    data = next(iter(snapshots.values()))
    config = AgentConfig.for_algorithm("jpal-ha")
    damaged = bytearray(data)
    damaged[len(damaged) // 2] ^= 1
    with pytest.raises(snapshot.SnapshotUnreadable, match="checksum"):
        snapshot.restore(bytes(damaged), config, DEFAULT_MAP, FAST)
    with pytest.raises(snapshot.SnapshotUnreadable, match="format"):
        snapshot.restore(b"not a snapshot", config, DEFAULT_MAP, FAST)
    with pytest.raises(snapshot.SnapshotUnreadable, match="configuration"):
        snapshot.restore(data, AgentConfig.for_algorithm("jpal"), DEFAULT_MAP, FAST)


def test_an_agent_inside_an_episode_is_not_snapshot():
    agent = Agent(AgentConfig.for_algorithm("jpal-ha"), TrialRandomness.for_trial(3), record_events=True)
    agent.answer(HUMAN.answer(agent.pending))  # past the first gate: a question inside the episode
    assert not snapshot.at_episode_gate(agent)
    with pytest.raises(snapshot.NotAtEpisodeGate):
        snapshot.snapshot_bytes(agent)


def test_the_snapshot_covers_every_field_of_the_agent():
    agent = Agent(AgentConfig.for_algorithm("jpal-ha"), TrialRandomness.for_trial(3), record_events=True)
    objects = [agent, agent.policy, agent.policy.optimizer, agent.memory, agent.recorded, agent.patterns, agent.env]
    for obj in objects:
        assert set(vars(obj)) == snapshot.COVERED_FIELDS[type(obj).__name__], type(obj).__name__
