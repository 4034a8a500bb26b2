import math

import pytest
import torch

from lanegraph.models.positional_encoding import sine_embedding_1d, sine_embedding_2d


def test_1d_matches_detr_frequencies():
    e = sine_embedding_1d(torch.tensor([0.0, 1.0, -2.0]), 8)
    assert e.shape == (3, 8)
    torch.testing.assert_close(e[1, 0], torch.tensor(math.sin(1.0)))
    torch.testing.assert_close(e[1, 1], torch.tensor(math.cos(1.0)))
    torch.testing.assert_close(e[2, 2], torch.tensor(math.sin(-2.0 / 10000 ** (2 / 8))))
    with pytest.raises(ValueError):
        sine_embedding_1d(torch.zeros(2), 7)


def test_2d_layout_and_distinct_positions():
    e = sine_embedding_2d(5, 7, 16)
    assert e.shape == (16, 5, 7)
    # First half depends only on the row, second half only on the column.
    torch.testing.assert_close(e[:8, 2, 0], e[:8, 2, 6])
    torch.testing.assert_close(e[8:, 0, 3], e[8:, 4, 3])
    flat = e.flatten(1).T
    assert torch.cdist(flat, flat).fill_diagonal_(1.0).min() > 1e-3
