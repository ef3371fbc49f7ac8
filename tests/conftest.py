import pytest
import torch


@pytest.fixture(autouse=True)
def _few_threads():
    """Tests run on 2-core CI machines; keep torch from oversubscribing them."""
    previous = torch.get_num_threads()
    torch.set_num_threads(min(previous, 2))
    yield
    torch.set_num_threads(previous)


def generator(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)
