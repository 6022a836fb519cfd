"""The fast numerics (matmul convolutions, hand gradients, direct Adam) against the reference ones.

Float64 copies of the network make the comparisons exact up to rounding at 1e-12, so a wrong
index, transpose or chain-rule term fails them; float32 runs are then only rounding apart.
"""

import copy
import dataclasses
import importlib.util
import json
import subprocess
import sys
import threading

import pytest
import torch

from app.core.algorithms import AgentConfig
from app.core.convolution import HandDifferentiatedNetwork, MatmulNetwork, selection_matrix
from app.core.gridworld import DEFAULT_MAP
from app.core.numerics import FAST, LEAN, NUMERICS, DirectAdam, Speedups
from app.core.policy import (
    PolicyLearner,
    PolicyNetwork,
    PreferenceBatch,
    StateEncoder,
    preference_logit_gradient,
    preference_loss,
)
from app.core.trial import run_trial
from tests.pinned_results import PLAN, STATISTICAL_TRIALS, assert_same_bits, assert_same_statistics, pinned_rows

# The textbook version every speed-up is measured against (the benchmark's first rung): one
# forward pass per entry, autograd, torch's own Adam loop.
STRAIGHTFORWARD = Speedups(
    distinct_states=False, matmul_convolutions=False, fused_adam=False, direct_adam=False, hand_gradients=False
)


def float64_network(seed: int = 3) -> PolicyNetwork:
    return PolicyNetwork(generator=torch.Generator().manual_seed(seed)).double()


def some_batch(dtype: torch.dtype = torch.float64) -> PreferenceBatch:
    positions = DEFAULT_MAP.free_positions()[:7]
    boards, local = StateEncoder(DEFAULT_MAP).batch(positions)
    generator = torch.Generator().manual_seed(11)
    entries = 15
    state_index = torch.randint(len(positions), (entries,), generator=generator)
    first = torch.randint(4, (entries,), generator=generator)
    second = (first + torch.randint(1, 4, (entries,), generator=generator)) % 4  # never equal to first
    mu = torch.tensor([0.0, 0.25, 0.5, 0.75, 1.0], dtype=dtype)[torch.randint(5, (entries,), generator=generator)]
    return PreferenceBatch(boards.to(dtype), local.to(dtype), state_index, first, second, mu)


def test_selection_matrix_picks_each_window_and_zero_padding():
    selection = selection_matrix(2, 3, 1, 1, 0, 1)  # conv4's input: 2x3 padded to 4x4 -> 2x2 outputs
    assert selection.shape == (9 * 4, 6)
    # output cell (0, 0), tap (0, 0) is the padding row on top: nothing selected
    assert selection[0].sum() == 0
    # output cell (0, 0), tap (1, 0) is input cell (0, 0); tap (2, 2) is input cell (1, 2)
    assert selection[3 * 4 + 0].tolist() == [1, 0, 0, 0, 0, 0]
    assert selection[8 * 4 + 0].tolist() == [0, 0, 0, 0, 0, 1]
    assert selection.sum(1).max() == 1  # at most one input cell per (tap, output cell)


def test_matmul_network_computes_the_module_function():
    network = float64_network()
    batch = some_batch()
    matmul = MatmulNetwork(network)
    with torch.no_grad():
        expected = network(batch.boards, batch.local)
        got = matmul(matmul.first_layer_input(batch.boards), batch.local)
    assert torch.allclose(got, expected, rtol=0, atol=1e-12)


def test_hand_gradients_equal_autograd():
    reference = float64_network()
    hand = copy.deepcopy(reference)
    batch = some_batch()
    preference_loss(reference(batch.boards, batch.local), batch).backward()
    network = HandDifferentiatedNetwork(hand)
    network.gradients(
        network.first_layer_input(batch.boards), batch.local, lambda z: preference_logit_gradient(z, batch)
    )
    for (name, expected), got in zip(reference.named_parameters(), hand.parameters(), strict=True):
        assert got.grad is not None and got.grad.shape == expected.shape, name
        scale = float(expected.grad.abs().max())
        assert scale > 0, name
        assert float((got.grad - expected.grad).abs().max()) <= 1e-10 * scale, name


def test_direct_adam_is_bit_identical_to_torch_fused_adam():
    torch_net, direct_net = float64_network().float(), float64_network().float()
    torch_adam = torch.optim.Adam(torch_net.parameters(), lr=0.001, fused=True)
    direct_adam = DirectAdam(list(direct_net.parameters()), lr=0.001)
    batch = some_batch(torch.float32)
    for step in range(6):
        if step == 3:  # the stale-call boost changes the rate mid-run
            torch_adam.param_groups[0]["lr"] = direct_adam.lr = 0.01
        for network, optimizer in ((torch_net, torch_adam), (direct_net, direct_adam)):
            optimizer.zero_grad()
            preference_loss(network(batch.boards, batch.local), batch).backward()
            optimizer.step()
    for a, b in zip(torch_net.parameters(), direct_net.parameters(), strict=True):
        assert torch.equal(a, b)


def test_inconsistent_speedups_are_refused():
    with pytest.raises(ValueError, match="fused_adam"):
        Speedups(fused_adam=False, direct_adam=True)
    with pytest.raises(ValueError, match="matmul_convolutions"):
        Speedups(matmul_convolutions=False, hand_gradients=True)


# The compiled numerics' bits depend on OpenBLAS's thread count inside its kernels, which is set
# when SciPy's BLAS first loads (app.core.compiled_network.kernels): one thread in a trial process,
# as `jpal simulate` runs it, but whatever SciPy chose in a test process that loaded it earlier. So
# its trials are computed in a process of their own.
FRESH_PROCESS_TRIALS = """
import json, sys
from app.core.algorithms import AgentConfig
from app.core.numerics import NUMERICS
from app.core.trial import run_trial
numerics, algorithm, seed, trials = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
config = AgentConfig.for_algorithm(algorithm)
rows = [run_trial(config, seed, i, speedups=NUMERICS[numerics]).as_row() for i in range(trials)]
print(json.dumps(rows))
"""


# The compiled numerics is an extra (jpal-ha-lab[compiled]): .venv has it (the dev extras), the
# 3.12/3.13 venvs of scripts/test-pythons.sh do not, and there choosing it is the one-line error
# that tests/core/test_compiled_network.py checks.
NEEDS_NUMBA = pytest.mark.skipif(
    importlib.util.find_spec("numba") is None, reason="the compiled extra (numba) is not installed"
)


def trials_in_a_fresh_process(numerics: str, algorithm: str, seed: int, trials: range) -> dict[int, dict]:
    command = [sys.executable, "-c", FRESH_PROCESS_TRIALS, numerics, algorithm, str(seed), str(len(trials))]
    completed = subprocess.run(command, capture_output=True, text=True, timeout=900, check=True)
    return dict(enumerate(json.loads(completed.stdout)))


@pytest.mark.parametrize("algorithm", ["parenting", "jpal-ha"])
@pytest.mark.parametrize(
    "numerics",
    ["exact", "fast", "lean", "lean-ftz", pytest.param("compiled", marks=[pytest.mark.subprocess, NEEDS_NUMBA])],
)
def test_each_numerics_reproduces_its_table1_trials(algorithm, numerics):
    """A name in NUMERICS must keep computing what it computed: stored sessions replay with it.
    EXACT the first release's trials (results/table1/exact), FAST this release's Table 1 run
    (results/table1), LEAN, LEAN_FTZ and COMPILED their own runs (results/lean, results/lean-ftz,
    results/compiled): bit for bit against this machine signature's pins, or in statistics where
    it has none (tests/pinned_results.py)."""
    config = AgentConfig.for_algorithm(algorithm)
    seed = PLAN["seed"]
    pinned = pinned_rows(numerics, algorithm)
    trials = range(2) if pinned is not None else range(STATISTICAL_TRIALS)
    if numerics == "compiled":
        computed = trials_in_a_fresh_process(numerics, algorithm, seed, trials)
    else:
        computed = {i: run_trial(config, seed, i, speedups=NUMERICS[numerics]).as_row() for i in trials}
    if pinned is not None:
        assert_same_bits(computed, pinned[:2])
    else:
        assert_same_statistics(numerics, algorithm, list(computed.values()))


def test_the_stale_call_boost_raises_the_rate_of_the_direct_adam():
    config = AgentConfig.for_algorithm("jpal-ha")
    learner = PolicyLearner(DEFAULT_MAP, config, torch.Generator().manual_seed(0), FAST)
    assert isinstance(learner.optimizer, DirectAdam) and learner.optimizer.lr == config.learning_rate
    for _ in range(config.stale_limit - 1):
        assert learner.train(None, 0) == 0
    assert learner.optimizer.lr == config.learning_rate
    learner.train(None, 0)  # the 20th call without a new entry
    assert learner.optimizer.lr == pytest.approx(config.learning_rate * config.lr_boost)


@pytest.mark.parametrize("speedups", [FAST, STRAIGHTFORWARD], ids=["fast", "straightforward"])
def test_every_numerics_is_deterministic_and_finds_the_policy(speedups):
    config = AgentConfig.for_algorithm("jpal-ha")
    first = run_trial(config, 5, 1, speedups=speedups)
    again = run_trial(config, 5, 1, speedups=speedups)
    assert first.optimal_found
    assert first.as_row() | {"seconds": 0} == again.as_row() | {"seconds": 0}


SUBNORMAL = 1e-39  # below float32's smallest normal number, about 1.18e-38


# torch.set_flush_denormal returns whether this CPU can flush (x86 with SSE3, AArch64); False keeps IEEE.
needs_flushing = pytest.mark.skipif(
    not torch.set_flush_denormal(False), reason="this CPU cannot flush subnormals (torch.set_flush_denormal)"
)


def _times_one(value: float) -> float:
    return float(torch.tensor([value], dtype=torch.float32).mul(1.0)[0])


@needs_flushing
def test_lean_ftz_trains_with_subnormals_flushed_and_only_while_training():
    """The one difference of LEAN_FTZ: inside its training mode a subnormal float32 counts as
    zero; outside it, and in every other numerics' training mode, it is kept."""
    assert NUMERICS["lean-ftz"] == dataclasses.replace(LEAN, flush_subnormals=True)
    assert _times_one(SUBNORMAL) > 0
    with NUMERICS["lean-ftz"].training_mode():
        assert _times_one(SUBNORMAL) == 0.0
        assert _times_one(1e-30) > 0  # normal numbers are untouched
    assert _times_one(SUBNORMAL) > 0  # off again afterwards
    for name in ("exact", "fast", "lean"):
        with NUMERICS[name].training_mode():
            assert _times_one(SUBNORMAL) > 0, name
    with pytest.raises(RuntimeError), NUMERICS["lean-ftz"].training_mode():
        raise RuntimeError("a training call that fails")
    assert _times_one(SUBNORMAL) > 0  # off again after a failure too


@needs_flushing
def test_flushing_on_one_thread_leaves_the_others_alone():
    """The server trains sessions of different numerics on different threads at once: the mode
    is the training thread's own (the CPU's MXCSR register is per thread)."""
    inside, release, seen = threading.Event(), threading.Event(), []

    def train() -> None:
        with NUMERICS["lean-ftz"].training_mode():
            seen.append(_times_one(SUBNORMAL))
            inside.set()
            release.wait(10)

    worker = threading.Thread(target=train)
    worker.start()
    assert inside.wait(10)
    assert _times_one(SUBNORMAL) > 0  # this thread, while the other one trains flushed
    release.set()
    worker.join(10)
    assert seen == [0.0]


@needs_flushing
def test_a_lean_ftz_learner_flushes_inside_train(monkeypatch):
    """PolicyLearner.train runs its epochs in the numerics' training mode."""
    config = AgentConfig.for_algorithm("jpal-ha")
    learner = PolicyLearner(DEFAULT_MAP, config, torch.Generator().manual_seed(3), NUMERICS["lean-ftz"])
    seen = []
    step = learner.computation.step
    monkeypatch.setattr(learner.computation, "step", lambda: (seen.append(_times_one(SUBNORMAL)), step()))
    boards, local = learner.encoder.batch(DEFAULT_MAP.free_positions()[:3])
    batch = PreferenceBatch(
        boards, local, torch.arange(3), torch.tensor([0, 1, 2]), torch.tensor([1, 2, 3]), torch.ones(3)
    )
    assert learner.train(batch, 3) > 0
    assert seen and set(seen) == {0.0}
    assert _times_one(SUBNORMAL) > 0
