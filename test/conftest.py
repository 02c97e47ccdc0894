"""Shared fixtures and helpers; every random draw is seeded."""

from __future__ import annotations

import numpy as np
import pytest


def random_spd(rng: np.random.Generator, k: int, cond: float = 1e3) -> np.ndarray:
    """A random symmetric positive-definite matrix with condition number ``cond``."""
    q, _ = np.linalg.qr(rng.standard_normal((k, k)))
    eig = np.geomspace(1.0, cond, k)
    rng.shuffle(eig)
    m = (q * eig) @ q.T
    return 0.5 * (m + m.T)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
