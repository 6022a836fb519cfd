import pytest

from app.core.algorithms import AgentConfig
from app.services.analysis.summary_statistics import summarize
from app.services.simulation.batches import SimulationPlan, run_simulation


@pytest.mark.subprocess
def test_per_trial_results_do_not_depend_on_the_number_of_workers():
    plan = SimulationPlan(agent=AgentConfig.for_algorithm("parenting"), trials=3, seed=21)
    alone = run_simulation(plan, workers=1)
    pooled = run_simulation(plan, workers=2)
    assert [r.index for r in pooled] == [0, 1, 2]
    assert [(r.counters, r.answers, r.optimal_found) for r in alone] == [
        (r.counters, r.answers, r.optimal_found) for r in pooled
    ]


def test_q_learning_baseline_dies_while_learning():
    results = run_simulation(SimulationPlan(agent=None, trials=5, seed=1))
    assert all(r.optimal_found for r in results)
    assert min(r.counters.deaths for r in results) >= 10  # it has to drown to learn the water
    assert all(r.counters.btfqs == 0 for r in results)


def test_summary_uses_population_sd_and_a_t_interval():
    summary = summarize([1.0, 2.0, 3.0, 4.0])
    assert summary.mean == 2.5 and summary.n == 4
    assert summary.sd == (1.25**0.5)  # ddof=0, as the paper
    low, high = summary.ci95
    assert low < 2.5 < high and round(high - 2.5, 4) == round(3.182446 * (5 / 3) ** 0.5 / 2, 4)
    assert summarize([7.0]).ci95 is None


def test_a_plan_knows_only_the_named_numerics():
    config = AgentConfig.for_algorithm("parenting")
    assert SimulationPlan(agent=config, trials=1, seed=0, numerics="exact").numerics == "exact"
    with pytest.raises(ValueError, match="numerics must be one of fast, exact"):
        SimulationPlan(agent=config, trials=1, seed=0, numerics="quick")
