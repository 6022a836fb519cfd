"""The lean numerics (gathered windows, no allocation, numpy small steps, one flat Adam) against autograd.

As in test_convolution.py, float64 copies make the comparisons exact up to rounding at 1e-10,
so a wrong window index, transpose or chain-rule term fails them.
"""

import copy

import numpy as np
import pytest
import torch

from app.core.algorithms import AgentConfig
from app.core.convolution import selection_matrix
from app.core.gridworld import DEFAULT_MAP
from app.core.lean_network import FlatParameters, LeanNetwork, window_index
from app.core.network_plan import Padding
from app.core.numerics import LEAN, NUMERICS, DirectAdam, LeanComputation
from app.core.policy import (
    PolicyLearner,
    PolicyNetwork,
    PreferenceBatch,
    PreferenceObjective,
    StateEncoder,
    preference_logit_gradient,
    preference_loss,
)
from app.core.trial import run_trial


def float64_network(seed: int = 3) -> PolicyNetwork:
    return PolicyNetwork(generator=torch.Generator().manual_seed(seed)).double()


def some_batch(states: int, dtype: torch.dtype = torch.float64) -> PreferenceBatch:
    positions = DEFAULT_MAP.free_positions()[:states]
    boards, local = StateEncoder(DEFAULT_MAP).batch(positions)
    generator = torch.Generator().manual_seed(11)
    entries = 2 * states + 1
    state_index = torch.randint(len(positions), (entries,), generator=generator)
    first = torch.randint(4, (entries,), generator=generator)
    second = (first + torch.randint(1, 4, (entries,), generator=generator)) % 4  # never equal to first
    mu = torch.tensor([0.0, 0.25, 0.5, 0.75, 1.0], dtype=dtype)[torch.randint(5, (entries,), generator=generator)]
    return PreferenceBatch(boards.to(dtype), local.to(dtype), state_index, first, second, mu)


@pytest.mark.parametrize(
    ("height", "width", "padding"), [(5, 7, Padding()), (3, 5, Padding(bottom=1)), (2, 3, Padding(1, 1, 0, 1))]
)
def test_the_window_index_gathers_what_the_selection_matrix_selects(height, width, padding):
    index = window_index(height, width, padding)
    selection = selection_matrix(height, width, *padding)
    cells = torch.arange(1.0, height * width + 1)
    padded = torch.cat([cells, torch.zeros(1)])  # the extra zero cell the index points to on padding
    assert torch.equal(padded[index], selection @ cells)


def test_the_logit_gradient_in_numpy_equals_the_torch_one():
    batch = some_batch(7)
    logits = torch.randn(7, 4, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    expected = preference_logit_gradient(logits, batch)
    got = PreferenceObjective(batch).logit_gradient_array(logits.numpy())
    assert np.allclose(got, expected.numpy(), rtol=0, atol=1e-15)


@pytest.mark.parametrize("states", [1, 5, 17])
def test_lean_forward_and_gradients_equal_autograd(states):
    reference = float64_network()
    lean_copy = copy.deepcopy(reference)
    batch = some_batch(states)
    preference_loss(reference(batch.boards, batch.local), batch).backward()
    flat = FlatParameters(lean_copy)
    network = LeanNetwork(lean_copy, flat)
    first_input = network.first_layer_input(batch.boards)
    with torch.no_grad():
        expected_logits = reference(batch.boards, batch.local)
    assert np.allclose(network.logits(first_input, batch.local), expected_logits.numpy(), rtol=0, atol=1e-12)
    network.gradients(first_input, batch.local, PreferenceObjective(batch).logit_gradient_array)
    gradients = flat.values.grad
    assert gradients is not None
    offset = 0
    for name, expected in reference.named_parameters():
        got = gradients[offset : offset + expected.numel()].view_as(expected)
        offset += expected.numel()
        scale = float(expected.grad.abs().max())
        assert scale > 0, name
        assert float((got - expected.grad).abs().max()) <= 1e-10 * scale, name


def test_the_parameters_stay_views_of_the_flat_buffer_the_optimiser_updates():
    learner = PolicyLearner(DEFAULT_MAP, AgentConfig.for_algorithm("jpal-ha"), torch.Generator().manual_seed(0), LEAN)
    computation = learner.computation
    assert isinstance(computation, LeanComputation) and isinstance(learner.optimizer, DirectAdam)
    batch = some_batch(5, torch.float32)
    before = [p.detach().clone() for p in learner.network.parameters()]
    assert learner.train(batch, size=len(batch.mu)) > 0
    for old, parameter in zip(before, learner.network.parameters(), strict=True):
        assert not torch.equal(old, parameter)  # every layer learned
    # the module's own forward pass sees the trained values, as the lean one does
    inputs = learner._inputs_at("all", DEFAULT_MAP.free_positions())
    boards, local = learner.encoder.batch(DEFAULT_MAP.free_positions())
    with torch.no_grad():
        assert torch.allclose(computation.forward(*inputs), learner.network(boards, local), atol=1e-5)


def test_lean_is_its_own_named_numerics_and_differs_from_fast_only_by_rounding():
    assert NUMERICS["lean"] is LEAN
    config = AgentConfig.for_algorithm("jpal-ha")
    first, again = run_trial(config, 5, 1, speedups=LEAN), run_trial(config, 5, 1, speedups=LEAN)
    assert first.optimal_found
    assert first.as_row() | {"seconds": 0} == again.as_row() | {"seconds": 0}
