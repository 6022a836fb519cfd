import math

import pytest
import torch

from app.core.algorithms import AgentConfig
from app.core.gridworld import DEFAULT_MAP
from app.core.policy import PolicyNetwork, PreferenceBatch, StateEncoder, epochs_for, preference_loss


def test_parameter_count_and_shapes():
    network = PolicyNetwork(generator=torch.Generator().manual_seed(0))
    assert sum(p.numel() for p in network.parameters()) == 78_088
    boards, local = StateEncoder(DEFAULT_MAP).batch([(1, 5), (2, 3), (5, 4)])
    assert boards.shape == (3, 5, 7, 9) and local.shape == (3, 4)
    assert network(boards, local).shape == (3, 4)


def test_encoding_is_one_hot_with_agent_channel_and_raw_neighbours():
    boards, local = StateEncoder(DEFAULT_MAP).encode((2, 4))
    assert torch.equal(boards.sum(0), torch.ones(7, 9))  # exactly one channel per cell
    assert boards[2, 2, 4] == 1 and boards[1, 2, 4] == 0  # agent channel, not free road
    assert local.tolist() == [1.0, 3.0, 1.0, 1.0]  # up free, down water, left/right free


def test_initialisation_comes_from_the_generator():
    a = PolicyNetwork(generator=torch.Generator().manual_seed(7))
    b = PolicyNetwork(generator=torch.Generator().manual_seed(7))
    c = PolicyNetwork(generator=torch.Generator().manual_seed(8))
    assert all(torch.equal(x, y) for x, y in zip(a.parameters(), b.parameters(), strict=True))
    assert not torch.equal(a.conv1.weight, c.conv1.weight)


def test_loss_against_hand_computation():
    logits = torch.log(torch.tensor([[0.1, 0.2, 0.3, 0.4], [0.25, 0.25, 0.25, 0.25]]))
    batch = PreferenceBatch(
        boards=torch.empty(0),
        local=torch.empty(0),
        state_index=torch.tensor([0, 1, 0]),
        first=torch.tensor([3, 0, 1]),
        second=torch.tensor([0, 2, 2]),
        mu=torch.tensor([0.75, 1.0, 0.0]),
    )
    eps = 1e-7

    def term(p1, p2, mu):
        rho = (p1 + eps) / (p1 + p2 + 2 * eps)
        return -(mu * math.log(rho) + (1 - mu) * math.log(1 - rho))

    expected = (term(0.4, 0.1, 0.75) + term(0.25, 0.25, 1.0) + term(0.2, 0.3, 0.0)) / 3
    assert preference_loss(logits, batch).item() == pytest.approx(expected, rel=1e-5)


def test_epoch_rule():
    config = AgentConfig.for_algorithm("jpal-ha")
    assert epochs_for(config, 2, 7) == (18, 0, False)  # 9 per new entry, stale count reset
    assert epochs_for(config, 0, 5) == (1, 6, False)  # nothing new: one epoch
    assert epochs_for(config, 0, 19) == (40, 0, True)  # 20th stale call: 40 epochs, lr x10
    no_scheduler = AgentConfig.for_algorithm("jpal-ha", lr_scheduler=False)
    assert epochs_for(no_scheduler, 0, 19) == (1, 20, False)
