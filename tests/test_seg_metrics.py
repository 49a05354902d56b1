"""Tests for the confusion matrix, pixel accuracy and mean IU."""

import math

import numpy as np
import pytest

from shelfpick.perception.seg_metrics import (
    ConfusionMatrix,
    mean_iu,
    per_class_iu,
    pixel_accuracy,
)


def test_hand_computed_matrix_and_measures():
    confusion = ConfusionMatrix(3)
    confusion.update(np.array([[0, 0], [1, 1]]), np.array([[0, 1], [1, 1]]))
    np.testing.assert_array_equal(confusion.matrix, [[1, 1, 0], [0, 2, 0], [0, 0, 0]])
    assert confusion.pixel_accuracy() == pytest.approx(3 / 4)
    iu = confusion.per_class_iu()
    assert iu[0] == pytest.approx(1 / 2)  # 1 / (2 + 1 - 1)
    assert iu[1] == pytest.approx(2 / 3)  # 2 / (2 + 3 - 2)
    assert math.isnan(iu[2])  # absent: excluded from the mean
    assert confusion.mean_iu() == pytest.approx((1 / 2 + 2 / 3) / 2)


def test_perfect_prediction():
    labels = np.array([0, 1, 2, 2, 4])
    confusion = ConfusionMatrix(5)
    confusion.update(labels, labels)
    assert confusion.pixel_accuracy() == 1.0
    assert confusion.mean_iu() == 1.0
    assert np.isnan(confusion.per_class_iu()[3])


def test_all_wrong_prediction():
    confusion = ConfusionMatrix(4)
    confusion.update(np.zeros(10, dtype=int), np.ones(10, dtype=int))
    assert confusion.pixel_accuracy() == 0.0
    # Class 1 is predicted but absent from the ground truth: it counts with IU 0 (FCN's rule).
    np.testing.assert_array_equal(confusion.per_class_iu()[:2], [0.0, 0.0])
    assert confusion.mean_iu() == 0.0


def test_accumulation_over_images_equals_one_update():
    rng = np.random.default_rng(3)
    gts = [rng.integers(0, 6, (7, 9)) for _ in range(4)]
    preds = [rng.integers(0, 6, (7, 9)) for _ in range(4)]
    accumulated = ConfusionMatrix(6)
    for gt, pred in zip(gts, preds, strict=True):
        accumulated.update(gt, pred)
    once = ConfusionMatrix(6)
    once.update(np.stack(gts), np.stack(preds))
    np.testing.assert_array_equal(accumulated.matrix, once.matrix)
    assert accumulated.matrix.sum() == 4 * 7 * 9
    # The mean IU of an accumulated matrix is not the mean of per-image mean IUs: check the former.
    matrix = accumulated.matrix.astype(float)
    expected = np.mean(np.diag(matrix) / (matrix.sum(0) + matrix.sum(1) - np.diag(matrix)))
    assert mean_iu(accumulated.matrix) == pytest.approx(expected)


def test_ignore_label_and_empty_matrix():
    confusion = ConfusionMatrix(3, ignore_label=255)
    confusion.update(np.array([255, 1]), np.array([0, 1]))
    assert confusion.matrix.sum() == 1
    assert math.isnan(pixel_accuracy(np.zeros((3, 3))))
    assert math.isnan(mean_iu(np.zeros((3, 3))))
    confusion.reset()
    assert confusion.matrix.sum() == 0


def test_bad_input_names_the_value():
    confusion = ConfusionMatrix(3)
    with pytest.raises(ValueError, match="shape"):
        confusion.update(np.zeros((2, 2), int), np.zeros((2, 3), int))
    with pytest.raises(ValueError, match="pred label 7"):
        confusion.update(np.zeros(2, int), np.array([0, 7]))
    with pytest.raises(ValueError, match="gt label -1"):
        confusion.update(np.array([-1, 0]), np.zeros(2, int))
    with pytest.raises(ValueError, match="integer"):
        confusion.update(np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="square"):
        per_class_iu(np.zeros((2, 3)))
