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


def pytest_collection_modifyitems(config, items):
    """Run the Ray tests last. After a local Ray instance has run in this process, torch's CPU
    ops here slow down many times over (the synthetic training test took 187 s after Ray and 7 s
    before), so nothing that trains or times runs after it."""
    items.sort(key=lambda item: item.nodeid.startswith("tests/test_ray.py"))
