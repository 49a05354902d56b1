"""The order's list of a bin's contents as a prior on the segmenter's probabilities."""

import numpy as np
import pytest

from shelfpick.perception.label_prior import allowed_label_mask, restrict_to_labels


def test_the_mask_always_allows_the_background():
    mask = allowed_label_mask([3, 7], 10)
    np.testing.assert_array_equal(np.flatnonzero(mask), [0, 3, 7])


@pytest.mark.parametrize("label", [-1, 10, 2.5, True])
def test_a_bad_label_is_named(label):
    with pytest.raises(ValueError, match="allowed labels"):
        allowed_label_mask([1, label], 10)


def test_restriction_renormalizes_over_the_allowed_labels():
    probabilities = np.array([[[0.1, 0.2, 0.6, 0.1], [0.5, 0.1, 0.1, 0.3]]], dtype=np.float32)
    restricted = restrict_to_labels(probabilities, allowed_label_mask([1], 4))
    # Pixel 0: label 2 (absent) held most of the mass; of what is left, label 1 wins 2:1.
    np.testing.assert_allclose(restricted[0, 0], [1 / 3, 2 / 3, 0, 0], atol=1e-6)
    np.testing.assert_allclose(restricted[0, 1], [5 / 6, 1 / 6, 0, 0], atol=1e-6)
    assert restricted.dtype == np.float32
    np.testing.assert_allclose(probabilities.sum(axis=2), 1.0)  # the input is left alone


def test_a_pixel_with_no_allowed_mass_becomes_background():
    probabilities = np.zeros((1, 1, 4), dtype=np.float32)
    probabilities[0, 0, 3] = 1.0
    restricted = restrict_to_labels(probabilities, allowed_label_mask([1], 4))
    np.testing.assert_array_equal(restricted[0, 0], [1, 0, 0, 0])


def test_a_mask_of_the_wrong_length_is_refused():
    with pytest.raises(ValueError, match="shape"):
        restrict_to_labels(np.full((2, 2, 4), 0.25, np.float32), np.ones(5, dtype=bool))
