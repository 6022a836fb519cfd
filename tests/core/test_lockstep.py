"""The batched numerics: its epoch against the fast numerics', its Adam against torch's, and a
trial's independence from the trials it shares a batch with."""

import random

import pytest
import torch

from app.core import torch_kernels
from app.core.agent import Agent
from app.core.agent_events import TrainingRequest
from app.core.algorithms import AgentConfig
from app.core.batched_training import (
    PARAMETER_STRIDE,
    PARAMETERS,
    STATE_BUCKET,
    GroupInputs,
    NetworkInputs,
    RowAdam,
    group_gradients,
    padded_states,
)
from app.core.gridworld import DEFAULT_MAP
from app.core.lockstep import run_lockstep_trials
from app.core.memory import EmbracedMemory
from app.core.oracle import simulated_human_for
from app.core.policy import PolicyLearner, PreferenceBatch, PreferenceObjective
from app.core.queries import Ready
from app.core.randomness import TrialRandomness
from app.services.simulation.batches import SimulationPlan, run_simulation
from tests.pinned_results import PLAN, STATISTICAL_TRIALS, assert_same_bits, assert_same_statistics, pinned_rows

CONFIG = AgentConfig.for_algorithm("jpal-ha")


def learner_and_batch(seed: int, states: int, entries: int) -> tuple[PolicyLearner, PreferenceBatch]:
    """A fresh learner and a random X over ``states`` cells."""
    learner = PolicyLearner(DEFAULT_MAP, CONFIG, torch.Generator().manual_seed(seed))
    draw = random.Random(seed)
    memory = EmbracedMemory()
    cells = DEFAULT_MAP.free_positions()[:states]
    for index in range(entries):
        first, second = draw.sample(range(4), 2)
        memory.add(cells[index % states], first, second, draw.choice([0.0, 0.25, 0.5, 0.75, 1.0]))
    batch = memory.batch(learner.encoder)
    assert batch is not None
    return learner, batch


def flat_parameters(learner: PolicyLearner) -> torch.Tensor:
    row = torch.zeros(PARAMETER_STRIDE)
    row[:PARAMETERS] = torch.cat([p.detach().reshape(-1) for p in learner.network.parameters()])
    return row


def test_padding_is_a_function_of_the_state_count_only():
    assert [padded_states(s) for s in (1, STATE_BUCKET, STATE_BUCKET + 1)] == [
        STATE_BUCKET,
        STATE_BUCKET,
        2 * STATE_BUCKET,
    ]


@pytest.mark.parametrize("states", [3, 6])
def test_a_batched_gradient_is_the_fast_numerics_gradient(states):
    """Each row's gradient equals the hand gradients of the fast numerics up to rounding, with
    the padding states and entries contributing nothing."""
    learners = [learner_and_batch(seed, states, states + 3 * seed) for seed in range(3)]
    rows = torch.stack([flat_parameters(learner) for learner, _ in learners])
    inputs = GroupInputs.stack([NetworkInputs.of(batch) for _, batch in learners])
    grads = group_gradients(rows, inputs)
    for row, (learner, batch) in enumerate(learners):
        trained, first_input = learner._training_batch(batch)
        learner.computation.set_gradients(first_input, trained.local, PreferenceObjective(trained))
        expected = torch.cat([p.grad.reshape(-1) for p in learner.network.parameters()])
        torch.testing.assert_close(grads[row, :PARAMETERS], expected, rtol=1e-4, atol=1e-6)
        assert not grads[row, PARAMETERS:].any()


def test_row_adam_is_torch_fused_adam_for_each_row():
    """Rows with their own step counts and learning rates, updated in one call, get torch.optim.Adam's bits."""
    torch.manual_seed(0)
    parameters = torch.randn(3, PARAMETER_STRIDE)
    adam = RowAdam(parameters)
    references = [torch.nn.Parameter(parameters[row, :PARAMETERS].clone()) for row in range(3)]
    optimizers = [torch.optim.Adam([p], lr=0.001, fused=True) for p in references]
    for row in range(3):
        adam.reset(row, 0.001)
    for step in range(6):
        rows = [0, 2] if step % 2 else [0, 1, 2]  # row 1 skips some steps: its count lags
        rates = [0.01 if row == 2 and step > 2 else 0.001 for row in rows]
        grads = torch.randn(len(rows), PARAMETER_STRIDE)
        adam.step(rows, grads, rates)
        for position, row in enumerate(rows):
            optimizers[row].param_groups[0]["lr"] = rates[position]
            references[row].grad = grads[position, :PARAMETERS].clone()
            optimizers[row].step()
    for row in range(3):
        assert torch.equal(parameters[row, :PARAMETERS], references[row].detach())


def test_row_adam_without_the_private_kernel_gives_the_same_bits(monkeypatch):
    torch.manual_seed(1)
    grads = torch.randn(2, PARAMETER_STRIDE)
    results = []
    for kernels in (torch_kernels.KERNELS, torch_kernels.PrivateKernels.none()):
        monkeypatch.setattr(torch_kernels, "KERNELS", kernels)
        parameters = torch.ones(2, PARAMETER_STRIDE)
        adam = RowAdam(parameters)
        for row in range(2):
            adam.reset(row, 0.001)
        for _ in range(3):
            adam.step([0, 1], grads, [0.001, 0.01])
        results.append(parameters.clone())
    assert torch.equal(results[0], results[1])


def test_a_network_s_bits_do_not_depend_on_its_group():
    """The same network trained alone and at different places in groups of other networks
    (same padded state count, other entry counts) ends with the same bits."""
    mine = learner_and_batch(0, 5, 9)
    others = [learner_and_batch(seed, 6 + seed % 2, 5 + seed) for seed in range(1, 8)]
    endings = []
    for group in ([mine], [others[0], mine], [*others[:3], mine, *others[3:]]):
        rows = torch.stack([flat_parameters(learner) for learner, _ in group])
        adam = RowAdam(rows)
        for row in range(len(group)):
            adam.reset(row, 0.001)
        inputs = GroupInputs.stack([NetworkInputs.of(batch) for _, batch in group])
        for _ in range(3):
            adam.step(list(range(len(group))), group_gradients(rows, inputs), [0.001] * len(group))
        endings.append(rows[group.index(mine)].clone())
    assert torch.equal(endings[0], endings[1]) and torch.equal(endings[0], endings[2])


def test_an_externally_trained_agent_stops_at_each_training_call():
    agent = Agent(CONFIG, TrialRandomness.for_trial(1, 0), external_training=True)
    human = simulated_human_for(DEFAULT_MAP)
    while agent.training_request is None:
        assert agent.pending is not None
        agent.answer(human.answer(agent.pending))
    request = agent.training_request
    assert isinstance(request, TrainingRequest) and request.size == len(agent.memory)
    assert not agent.finished and agent.pending is None
    with pytest.raises(RuntimeError, match="training"):
        agent.answer(Ready())
    agent.resume()
    assert agent.training_request is None or agent.training_request is not request


def rows_of(results):
    return {r.index: r.as_row() | {"seconds": 0} for r in results}


@pytest.mark.subprocess
def test_a_trial_s_row_does_not_depend_on_k_or_on_the_workers():
    """Trial i's row is the same for K = 1, 8 and 32 and for 1 and 2 workers."""
    trials = 3
    plans = {k: SimulationPlan(agent=CONFIG, trials=trials, seed=3, numerics="batched", lockstep=k) for k in (1, 8, 32)}
    alone = rows_of(run_lockstep_trials(CONFIG, 3, range(trials), 1))
    assert sorted(alone) == list(range(trials))
    assert rows_of(run_simulation(plans[8])) == alone
    assert rows_of(run_simulation(plans[32])) == alone
    assert rows_of(run_simulation(plans[8], workers=2)) == alone
    assert all(row["optimal_found"] for row in alone.values())


def test_the_batched_numerics_is_simulation_only():
    with pytest.raises(ValueError, match="lockstep"):
        SimulationPlan(agent=CONFIG, trials=1, seed=0, numerics="batched", lockstep=0)
    from app.core.numerics import NUMERICS

    assert "batched" not in NUMERICS  # sessions cannot be stored with it


def test_a_sweep_in_lockstep_runs_the_batched_trials():
    from app.services.simulation.batches import LocalBackend
    from app.services.simulation.sweep import SweepConfig, run_sweep

    config = SweepConfig("jpal-ha", 0.95, 0.8, 0.8)
    [(_, results, _)] = list(run_sweep([config], 1, 6, LocalBackend(), numerics="batched", lockstep=4))
    assert rows_of(results) == rows_of(run_lockstep_trials(config.agent(), 6, [0], 1))


@pytest.mark.parametrize("algorithm", ["parenting", "jpal", "jpal-ha"])
def test_the_batched_numerics_reproduces_its_table1_trials(algorithm):
    """results/lockstep holds the batched numerics' run of Table 1's trials: its first four trials,
    trained together, must come out of the same computation (every column but the seconds) as
    this machine signature's pins, or in statistics where it has none (tests/pinned_results.py)."""
    pinned = pinned_rows("batched", algorithm)
    trials = range(4) if pinned is not None else range(STATISTICAL_TRIALS)
    results = rows_of(run_lockstep_trials(AgentConfig.for_algorithm(algorithm), PLAN["seed"], trials, 4))
    if pinned is not None:
        assert_same_bits(results, pinned[:4])
    else:
        assert_same_statistics("batched", algorithm, list(results.values()))


def test_reordering_rows_moves_each_network_with_its_adam_state():
    rows = torch.randn(3, PARAMETER_STRIDE)
    adam = RowAdam(rows)
    for row in range(3):
        adam.reset(row, 0.001)
    grads = torch.randn(3, PARAMETER_STRIDE)
    adam.step([0, 2], grads, [0.001, 0.001])  # row 1 has taken no step
    before = [
        (rows[r, :PARAMETERS].clone(), adam.exp_avgs[r].clone(), adam.exp_avg_sqs[r].clone(), adam.steps[r])
        for r in range(3)
    ]
    assert adam.reorder([2, 0, 1]) == [0, 1, 2]
    for row, source in enumerate([2, 0, 1]):
        parameters, exp_avg, exp_avg_sq, step = before[source]
        assert torch.equal(rows[row, :PARAMETERS], parameters) and torch.equal(adam.exp_avgs[row], exp_avg)
        assert torch.equal(adam.exp_avg_sqs[row], exp_avg_sq) and adam.steps[row] is step
    assert adam.reorder([0, 1, 2]) == []


def test_lockstep_slots_are_arranged_so_each_state_count_is_one_run():
    from app.core.lockstep import _neighbouring

    assert _neighbouring([8, 8, 4, 4, None]) and _neighbouring([4, None, None])
    assert not _neighbouring([8, 4, 8]) and not _neighbouring([4, None, 4])
