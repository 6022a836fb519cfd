import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread() -> None:
    # As in the simulation workers: results must not depend on the thread count.
    torch.set_num_threads(1)
