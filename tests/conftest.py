import os

import pytest
import torch

from it2p_lite import data as D


@pytest.fixture(scope="session", autouse=True)
def _threads():
    torch.set_num_threads(2)


@pytest.fixture(scope="session")
def dataset():
    """The real dataset; missing data fails in CI (CI=true) and skips elsewhere."""
    try:
        return D.load_dataset()
    except D.DataError as e:
        if os.environ.get("CI"):
            pytest.fail(f"the dataset is required in CI: {e}")
        pytest.skip(str(e))
