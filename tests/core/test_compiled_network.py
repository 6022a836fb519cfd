"""The compiled numerics (the lean epoch compiled by Numba) against the lean one.

In float64 both compute the same function up to rounding, so forward pass, gradients and
several epochs of Adam must agree to 1e-10; a wrong window, transpose, chain-rule term or Adam
constant fails them. Skipped where Numba (the compiled extra) is not installed.
"""

import copy
import subprocess
import sys

import numpy as np
import pytest
import torch

pytest.importorskip("numba")

from app.core.algorithms import AgentConfig
from app.core.compiled_network import EXTRA_HINT, cache_directory
from app.core.gridworld import DEFAULT_MAP
from app.core.numerics import COMPILED, LEAN, NUMERICS, CompiledComputation
from app.core.policy import PolicyLearner, PolicyNetwork, PreferenceBatch, PreferenceObjective
from app.core.trial import run_trial
from tests.core.test_lean_network import float64_network, some_batch


def lean_and_compiled(states: int):
    lean_network = float64_network()
    compiled_network = copy.deepcopy(lean_network)
    lean = LEAN.computation(lean_network, 1e-3)
    compiled = COMPILED.computation(compiled_network, 1e-3)
    assert isinstance(compiled, CompiledComputation)
    batch = some_batch(states)
    return lean, compiled, batch


@pytest.mark.parametrize("states", [1, 5, 10, 17])
def test_compiled_forward_and_gradients_equal_lean_in_float64(states):
    lean, compiled, batch = lean_and_compiled(states)
    lean_input, compiled_input = lean.network_input(batch.boards), compiled.network_input(batch.boards)
    expected = lean.forward(lean_input, batch.local).numpy()
    assert np.allclose(compiled.forward(compiled_input, batch.local).numpy(), expected, rtol=0, atol=1e-12)
    objective = PreferenceObjective(batch)
    lean.set_gradients(lean_input, batch.local, objective)
    compiled.set_gradients(compiled_input, batch.local, objective)
    lean_grad, compiled_grad = lean.flat.values.grad, compiled.flat.values.grad
    assert lean_grad is not None and compiled_grad is not None
    assert torch.count_nonzero(lean_grad) > 20_000  # a real gradient, not zeros on both sides
    assert torch.allclose(compiled_grad, lean_grad, rtol=0, atol=1e-10)


@pytest.mark.parametrize("states", [5, 17])
def test_compiled_epochs_with_adam_equal_lean_in_float64(states):
    lean, compiled, batch = lean_and_compiled(states)
    objective = PreferenceObjective(batch)
    lean_input, compiled_input = lean.network_input(batch.boards), compiled.network_input(batch.boards)
    before = compiled.flat.values.detach().clone()
    for lr in (1e-3, 5e-3):  # the boosted learning rate of the epoch rule takes effect too
        lean.set_learning_rate(lr)
        compiled.set_learning_rate(lr)
        lean.train_epochs(lean_input, batch.local, objective, 4)
        compiled.train_epochs(compiled_input, batch.local, objective, 4)
    assert not torch.allclose(compiled.flat.values, before, rtol=0, atol=1e-6)  # it trained
    assert torch.allclose(compiled.flat.values, lean.flat.values, rtol=0, atol=1e-10)
    for lean_moment, compiled_moment in zip(
        (*lean.optimizer.exp_avgs, *lean.optimizer.exp_avg_sqs),
        (*compiled.optimizer.exp_avgs, *compiled.optimizer.exp_avg_sqs),
        strict=True,
    ):
        assert torch.allclose(compiled_moment, lean_moment, rtol=0, atol=1e-10)
    assert compiled.optimizer.step_count.item() == lean.optimizer.step_count.item() == 8


@pytest.mark.parametrize("shape", [(6, 6), (7, 10)])
def test_the_adaptive_pool_variant_equals_autograd_in_float64(shape):
    """Other board shapes: padding 1 everywhere and adaptive max-pooling, against the module's
    own forward pass and autograd (what lean falls back to there), Adam included."""
    reference = PolicyNetwork(shape, torch.Generator().manual_seed(5)).double()
    compiled_network = copy.deepcopy(reference)
    torch_numerics = LEAN.computation(reference, 1e-3)
    compiled = COMPILED.computation(compiled_network, 1e-3)
    generator = torch.Generator().manual_seed(4)
    states = 9
    boards = torch.nn.functional.one_hot(torch.randint(5, (states, *shape), generator=generator), 5)
    boards = boards.permute(0, 3, 1, 2).double()
    local = torch.randint(5, (states, 4), generator=generator).double()
    entries = 2 * states
    first = torch.randint(4, (entries,), generator=generator)
    batch = PreferenceBatch(
        boards, local, torch.arange(entries) % states, first, (first + 1) % 4,
        torch.rand(entries, generator=generator, dtype=torch.float64),
    )  # fmt: skip
    objective = PreferenceObjective(batch)
    compiled_input = compiled.network_input(boards)
    with torch.no_grad():
        expected = reference(boards, local)
    assert torch.allclose(compiled.forward(compiled_input, local), expected, rtol=0, atol=1e-12)
    torch_numerics.set_gradients(boards, local, objective)
    compiled.set_gradients(compiled_input, local, objective)
    expected_grad = torch.cat([p.grad.reshape(-1) for p in reference.parameters()])
    assert compiled.flat.values.grad is not None
    assert torch.allclose(compiled.flat.values.grad, expected_grad, rtol=0, atol=1e-10)
    torch_numerics.train_epochs(boards, local, objective, 5)
    compiled.train_epochs(compiled_input, local, objective, 5)
    trained = torch.cat([p.detach().reshape(-1) for p in reference.parameters()])
    assert torch.allclose(compiled.flat.values, trained, rtol=0, atol=1e-10)


def test_one_call_of_n_epochs_equals_n_single_epochs():
    """train_epochs (one compiled call) is set_gradients + step repeated, bit for bit."""
    _, looped, batch = lean_and_compiled(7)
    _, single_call, _ = lean_and_compiled(7)
    objective = PreferenceObjective(batch)
    inputs = looped.network_input(batch.boards)
    assert torch.equal(single_call.network_input(batch.boards), inputs)
    for _ in range(3):
        looped.set_gradients(inputs, batch.local, objective)
        looped.step()
    single_call.train_epochs(inputs, batch.local, objective, 3)
    assert torch.equal(single_call.flat.values, looped.flat.values)


def test_a_compiled_trial_is_reproducible_and_trains_in_float32():
    config = AgentConfig.for_algorithm("jpal-ha")
    first, second = run_trial(config, 7, 0, speedups=NUMERICS["compiled"]), run_trial(config, 7, 0, speedups=COMPILED)
    assert first.counters == second.counters
    learner = PolicyLearner(DEFAULT_MAP, config, torch.Generator().manual_seed(1), COMPILED)
    assert isinstance(learner.computation, CompiledComputation)
    assert learner.computation.compiled.params.dtype == np.float32


def test_the_cache_directory_is_outside_the_package(tmp_path, monkeypatch):
    monkeypatch.setenv("JPAL_COMPILED_CACHE", str(tmp_path / "cache"))
    assert cache_directory() == tmp_path / "cache"
    monkeypatch.delenv("JPAL_COMPILED_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_directory() == tmp_path / "jpal-lab" / "numba"


@pytest.mark.subprocess
def test_without_numba_choosing_compiled_is_one_line_naming_the_extra():
    # a Python where `import numba` fails: None in sys.modules makes the import raise ImportError
    code = (
        "import sys; sys.modules['numba'] = None; sys.argv = ['jpal', *sys.argv[1:]]; from app.cli import main; main()"
    )
    args = [sys.executable, "-c", code, "simulate", "--algorithm", "jpal-ha", "--trials", "1", "--numerics", "compiled"]
    completed = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert completed.returncode != 0
    lines = completed.stderr.strip().splitlines()
    assert len(lines) == 1, completed.stderr
    assert EXTRA_HINT in lines[0]


def test_serve_compiles_before_serving_only_when_sessions_train_compiled(monkeypatch, capsys):
    from app.cli import serving
    from app.services import participant

    serving._compile_session_numerics()  # new sessions' numerics (lean-ftz) is not compiled: nothing to do
    assert capsys.readouterr().out == ""
    monkeypatch.setattr(participant, "SESSION_NUMERICS", "compiled")  # the name the CLI reads
    serving._compile_session_numerics()
    assert capsys.readouterr().out.startswith("Compiled the training epoch (compiled numerics) in ")
