"""The fence around torch's private functions: without them the learner takes the public API and
computes the same bits (a torch upgrade may cost speed, never correctness)."""

import re
from pathlib import Path

import pytest
import torch

from app.core import torch_kernels
from app.core.algorithms import AgentConfig
from app.core.gridworld import DEFAULT_MAP
from app.core.memory import EmbracedMemory
from app.core.numerics import EXACT, FAST, LEAN, DirectAdam, HandGradientComputation, LeanComputation
from app.core.policy import PolicyLearner
from app.core.torch_kernels import KERNELS, PrivateKernels

CORE = Path(__file__).resolve().parents[2] / "app" / "core"
PRIVATE_TORCH = re.compile(r"torch\.(_[A-Za-z]|ops\.)")

needs_private_kernels = pytest.mark.skipif(
    KERNELS.fused_adam is None or KERNELS.threshold_backward is None,
    reason="this torch lacks a private kernel, so there is no private path to compare with",
)


def trained_learner(speedups, calls: int = 24) -> PolicyLearner:
    """A learner after ``calls`` training calls on a small X, the stale-call boost among them."""
    config = AgentConfig.for_algorithm("jpal-ha")
    learner = PolicyLearner(DEFAULT_MAP, config, torch.Generator().manual_seed(4), speedups)
    memory = EmbracedMemory()
    for position, first, second, mu in [((1, 5), 0, 1, 0.75), ((2, 3), 1, 2, 1.0), ((1, 5), 2, 3, 0.25)]:
        memory.add(position, first, second, mu)
    for _ in range(calls):
        learner.train(memory.batch(learner.encoder), len(memory))
    return learner


def test_no_module_of_the_core_calls_a_private_torch_function_outside_the_fence():
    offenders = [
        f"{path.name}:{number}"
        for path in sorted(CORE.glob("*.py"))
        if path.name != "torch_kernels.py"
        for number, line in enumerate(path.read_text().splitlines(), start=1)
        if PRIVATE_TORCH.search(line)
    ]
    assert offenders == []


@needs_private_kernels
def test_relu_backward_without_the_private_operator_gives_the_same_bits(monkeypatch):
    generator = torch.Generator().manual_seed(2)
    relu_output = torch.randn(64, 40, generator=generator).relu_()
    relu_output[0, :5] = 0.0  # exact zeros: the gradient stops there too
    grad = torch.randn(64, 40, generator=generator)
    private = torch_kernels.relu_backward(grad, relu_output)
    monkeypatch.setattr(torch_kernels, "KERNELS", PrivateKernels.none())
    public = torch_kernels.relu_backward(grad, relu_output)
    assert torch.equal(private, public) and bool((public[0, :5] == 0).all())


@needs_private_kernels
@pytest.mark.parametrize("speedups", [FAST, EXACT, LEAN], ids=["fast", "exact", "lean"])
def test_a_learner_without_the_private_kernels_trains_to_the_same_bits(monkeypatch, speedups):
    private = trained_learner(speedups)
    assert isinstance(private.optimizer, DirectAdam)
    monkeypatch.setattr(torch_kernels, "KERNELS", PrivateKernels.none())
    public = trained_learner(speedups)
    assert isinstance(public.optimizer, torch.optim.Adam) and public.optimizer.defaults["fused"]
    assert public.optimizer.param_groups[0]["lr"] == pytest.approx(0.01)  # the boost reached it
    assert isinstance(public.computation, HandGradientComputation) == (speedups is FAST)
    assert isinstance(public.computation, LeanComputation) == (speedups is LEAN)
    for a, b in zip(private.network.parameters(), public.network.parameters(), strict=True):
        assert torch.equal(a, b)


def test_the_fused_kernel_refuses_to_run_when_missing(monkeypatch):
    monkeypatch.setattr(torch_kernels, "KERNELS", PrivateKernels.none())
    assert not torch_kernels.has_fused_adam()
    parameter = torch.zeros(3)
    with pytest.raises(RuntimeError, match="has_fused_adam"):
        torch_kernels.fused_adam_step(
            [parameter],
            [torch.ones(3)],
            [torch.zeros(3)],
            [torch.zeros(3)],
            [torch.ones(())],
            lr=0.1,
            betas=(0.9, 0.999),
            eps=1e-8,
        )
