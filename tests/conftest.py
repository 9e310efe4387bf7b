"""Shared test set-up: deterministic seeds, few threads, the golden RoAM fixtures."""

from pathlib import Path

import numpy as np
import pytest
import torch

FIXTURES = Path(__file__).parent / "fixtures"
ROAM_FIXTURES = FIXTURES / "roam"

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)
    np.random.seed(0)


@pytest.fixture
def roam_fixtures() -> Path:
    """The golden RoAM files (written by real TensorFlow); read-only: copy before modifying."""
    return ROAM_FIXTURES
