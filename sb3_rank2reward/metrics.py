"""Measures of how well a score follows progress through a trajectory."""

from __future__ import annotations

import numpy as np


def _ranks(values: np.ndarray) -> np.ndarray:
    """Ranks 0..n-1 with ties given their average rank."""
    order = np.argsort(values, kind="stable")
    ranks = np.empty(len(values), dtype=np.float64)
    ranks[order] = np.arange(len(values), dtype=np.float64)
    uniques, inverse = np.unique(values, return_inverse=True)
    if len(uniques) < len(values):
        ranks = np.bincount(inverse, weights=ranks)[inverse] / np.bincount(inverse)[inverse]
    return ranks


def pearson(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson correlation; 0 where either input is constant."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    x, y = x - x.mean(), y - y.mean()
    denominator = np.sqrt((x * x).sum() * (y * y).sum())
    return float((x * y).sum() / denominator) if denominator > 0 else 0.0


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """
    Spearman rank correlation (Pearson correlation of the ranks).

    Example:
        >>> spearman(np.array([1.0, 4.0, 9.0]), np.array([0.0, 1.0, 2.0]))
        1.0
    """
    return pearson(_ranks(np.asarray(x)), _ranks(np.asarray(y)))


def value_order_correlation(scores: np.ndarray) -> float:
    """
    VOC: Spearman correlation between a trajectory's per-frame scores and the frame index.

    Example:
        >>> value_order_correlation(np.array([0.1, 0.5, 0.4, 0.9]))
        0.8
    """
    return spearman(np.asarray(scores), np.arange(len(scores)))


def roc_auc(positives: np.ndarray, negatives: np.ndarray) -> float:
    """
    Area under the ROC curve: the probability that a random positive scores above a random negative.

    Example:
        >>> roc_auc(np.array([0.9, 0.8]), np.array([0.1, 0.85]))
        0.75
    """
    positives, negatives = np.asarray(positives, np.float64), np.asarray(negatives, np.float64)
    ranks = _ranks(np.concatenate([positives, negatives])) + 1
    n_pos, n_neg = len(positives), len(negatives)
    return float((ranks[:n_pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))
