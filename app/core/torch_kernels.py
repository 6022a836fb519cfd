"""The private torch functions the core calls, fenced in one place, each with a public fallback.

A private function (a leading underscore, or an ATen operator called through ``torch.ops``) may
change or vanish in any torch release. The core calls them only through this module, which looks
each one up once, when it is imported. Where one is missing, the callers take the public API
instead (``torch.optim.Adam(fused=True)`` for the fused Adam kernel, ``torch.where`` for the
ReLU's backward), which computes the same bits, only slower: a torch upgrade costs speed, never
correctness. tests/core/test_torch_kernels.py checks each fallback against the private path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch


def _aten_operator(name: str) -> Callable[..., Any] | None:
    try:
        return getattr(torch.ops.aten, name)
    except (AttributeError, RuntimeError):  # torch.ops raises either for an unknown operator
        return None


@dataclass(frozen=True)
class PrivateKernels:
    """The private functions found in the installed torch (None: missing)."""

    fused_adam: Callable[..., None] | None
    threshold_backward: Callable[..., torch.Tensor] | None

    @classmethod
    def of_installed_torch(cls) -> PrivateKernels:
        return cls(
            fused_adam=getattr(torch, "_fused_adam_", None),
            threshold_backward=_aten_operator("threshold_backward"),
        )

    @classmethod
    def none(cls) -> PrivateKernels:
        """As a torch without any of them would be (what the fallback tests install)."""
        return cls(fused_adam=None, threshold_backward=None)


KERNELS = PrivateKernels.of_installed_torch()


def has_fused_adam() -> bool:
    """Whether ``fused_adam_step`` can run; if not, use ``torch.optim.Adam(fused=True)``."""
    return KERNELS.fused_adam is not None


def fused_adam_step(
    parameters: list[torch.Tensor],
    grads: list[torch.Tensor],
    exp_avgs: list[torch.Tensor],
    exp_avg_sqs: list[torch.Tensor],
    step_counts: list[torch.Tensor],
    *,
    lr: float,
    betas: tuple[float, float],
    eps: float,
) -> None:
    """One Adam update in place (no weight decay, no amsgrad), the kernel ``torch.optim.Adam(fused=True)``
    runs, called the way it calls it."""
    kernel = KERNELS.fused_adam
    if kernel is None:
        raise RuntimeError("this torch has no torch._fused_adam_; check has_fused_adam() first")
    kernel(
        parameters,
        grads,
        exp_avgs,
        exp_avg_sqs,
        [],  # max_exp_avg_sqs: amsgrad only
        step_counts,
        amsgrad=False,
        lr=lr,
        beta1=betas[0],
        beta2=betas[1],
        weight_decay=0.0,
        eps=eps,
        maximize=False,
        grad_scale=None,
        found_inf=None,
    )


def relu_backward(grad: torch.Tensor, relu_output: torch.Tensor) -> torch.Tensor:
    """The gradient through a ReLU given its output: ``grad`` where the output is positive, else 0."""
    kernel = KERNELS.threshold_backward
    if kernel is None:
        # threshold_backward's own rule (output <= 0 gives 0), so the bits are the same
        return torch.where(relu_output <= 0, 0.0, grad)
    return kernel(grad, relu_output, 0)
