"""The sweep's grid: parsing the lists, the order of the configurations, their agents and files."""

from __future__ import annotations

import pytest

from app.services.simulation.sweep import MAX_CONFIGURATIONS, SweepConfig, grid, parse_algorithms, parse_probabilities


def test_lists_parse_in_the_order_given():
    assert parse_algorithms(" jpal-ha, JPAL ,parenting") == ("jpal-ha", "jpal", "parenting")
    assert parse_probabilities("0.95, 0.8,0,1,1e-1") == (0.95, 0.8, 0.0, 1.0, 0.1)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty item"),
        ("0.5,,0.8", "empty item"),
        ("1.01", "not within"),
        ("inf", "not within"),
        ("-1e-9", "not within"),
        ("0.5,.5", "repeated"),
        ("half", "not a number"),
        (",".join(["0.5"] * 101), "at most 100 values"),
    ],
)
def test_bad_probability_lists(text, message):
    with pytest.raises(ValueError, match=message):
        parse_probabilities(text)


def test_grid_is_the_product_with_algorithms_outermost():
    configs = grid(("jpal-ha", "jpal"), (0.8, 0.9), (0.5,), (0.5, 0.8))
    assert [(c.algorithm, c.p_btfq, c.p_atfq) for c in configs] == [
        ("jpal-ha", 0.8, 0.5),
        ("jpal-ha", 0.8, 0.8),
        ("jpal-ha", 0.9, 0.5),
        ("jpal-ha", 0.9, 0.8),
        ("jpal", 0.8, 0.5),
        ("jpal", 0.8, 0.8),
        ("jpal", 0.9, 0.5),
        ("jpal", 0.9, 0.8),
    ]
    assert len({c.file_name() for c in configs}) == len(configs)


def test_grid_size_is_capped():
    values = tuple(i / 1000 for i in range(MAX_CONFIGURATIONS + 1))
    assert len(grid(("jpal",), values[:MAX_CONFIGURATIONS], (0.5,), (0.5,))) == MAX_CONFIGURATIONS
    with pytest.raises(ValueError, match=f"{MAX_CONFIGURATIONS + 1} configurations; at most {MAX_CONFIGURATIONS}"):
        grid(("jpal",), values, (0.5,), (0.5,))


def test_a_configuration_is_the_published_agent_with_its_probabilities():
    config = SweepConfig("jpal-ha", 0.8, 0.5, 0.25)
    agent = config.agent()
    assert (agent.p_btfq, agent.p_rec, agent.p_atfq) == (0.8, 0.5, 0.25)
    assert agent.hypothetical_actions and agent.deadly_patterns and agent.justifications
    assert config.file_name() == "jpal-ha_btfq0.8_rec0.5_atfq0.25.csv"
