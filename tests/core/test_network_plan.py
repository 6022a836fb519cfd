"""The layer plan both network paths read (app.core.network_plan) against docs/algorithm.md §11.2."""

import ast
from pathlib import Path

import torch

from app.core.network_plan import CONVOLUTIONS, LINEARS, POOLED_CELLS, fixed_input_sizes, output_size
from app.core.policy import PolicyNetwork


def test_the_fixed_paddings_shrink_the_board_as_published():
    sizes = fixed_input_sizes()
    assert sizes == [(7, 9), (5, 7), (3, 5), (2, 3)]  # docs/algorithm.md §11.2's feature maps before each convolution
    assert output_size(*sizes[-1], CONVOLUTIONS[-1].fixed_padding) == POOLED_CELLS


def test_the_network_registers_the_planned_layers_in_plan_order():
    network = PolicyNetwork(generator=torch.Generator().manual_seed(0))
    names = [name for name, _ in network.named_children()]
    assert names == [layer.name for layer in CONVOLUTIONS] + [layer.name for layer in LINEARS]
    for planned in CONVOLUTIONS:
        assert network.layer(planned).weight.shape == (planned.out_channels, planned.in_channels, 3, 3)
    for planned in LINEARS:
        assert network.layer(planned).weight.shape == (planned.out_features, planned.in_features)


def test_other_board_shapes_take_the_adaptive_pool_variant():
    network = PolicyNetwork((5, 6), torch.Generator().manual_seed(0))
    assert not network.fixed_padding
    logits = network(torch.zeros(2, 5, 5, 6), torch.zeros(2, 4))
    assert logits.shape == (2, 4)


def test_the_matmul_side_never_imports_the_network_module():
    """convolution.py and numerics.py read the plan, not app.core.policy (which imports them)."""
    core = Path(__file__).resolve().parents[2] / "app" / "core"
    for module in ("network_plan.py", "convolution.py", "numerics.py", "torch_kernels.py"):
        tree = ast.parse((core / module).read_text())
        imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
        assert "app.core.policy" not in imported, module
