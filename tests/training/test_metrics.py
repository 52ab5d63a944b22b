"""Macro metrics and normalised confusion matrices against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from graspstate.training.metrics import compute_metrics, confusion_matrix, normalize_confusion, plot_confusion


def test_confusion_counts_true_rows_predicted_columns():
    cm = confusion_matrix([0, 0, 1, 2, 2, 2], [0, 1, 1, 2, 2, 0])
    assert cm.tolist() == [[1, 1, 0], [0, 1, 0], [1, 0, 2]]


def test_macro_scores_match_hand_computation():
    y_true = [0, 0, 1, 2, 2, 2]
    y_pred = [0, 1, 1, 2, 2, 0]
    m = compute_metrics(y_true, y_pred)
    # per class: precision 1/2, 1/2, 1; recall 1/2, 1, 2/3
    p = [0.5, 0.5, 1.0]
    r = [0.5, 1.0, 2 / 3]
    f = [2 * a * b / (a + b) for a, b in zip(p, r)]
    assert m.accuracy == pytest.approx(4 / 6)
    assert m.precision == pytest.approx(np.mean(p))
    assert m.recall == pytest.approx(np.mean(r))
    assert m.f1 == pytest.approx(np.mean(f))
    assert [c.support for c in m.per_class] == [2, 1, 3]
    assert [c.name for c in m.per_class] == ["sliding", "appropriate", "excessive"]


def test_never_predicted_class_scores_zero_and_absent_class_is_left_out():
    m = compute_metrics([0, 0, 1, 1], [0, 0, 0, 0])
    assert m.per_class[1].precision == 0.0 and m.per_class[1].recall == 0.0
    # class 2 appears in neither labels nor predictions: averaged over classes 0 and 1 only
    assert m.recall == pytest.approx(0.5)
    assert m.precision == pytest.approx((0.5 + 0.0) / 2)


def test_normalised_rows_sum_to_one_and_empty_row_stays_zero():
    norm = normalize_confusion(np.array([[2, 2, 0], [0, 0, 0], [1, 0, 3]]))
    assert norm[0].tolist() == [0.5, 0.5, 0.0]
    assert norm[1].tolist() == [0.0, 0.0, 0.0]
    assert norm[2].sum() == pytest.approx(1.0)


def test_bad_labels_are_rejected_with_a_clear_message():
    with pytest.raises(ValueError, match=r"y_pred: class indices must lie in \[0, 2\]"):
        compute_metrics([0, 1], [0, 3])
    with pytest.raises(ValueError, match="differ in length"):
        compute_metrics([0, 1], [0])
    with pytest.raises(ValueError, match="empty"):
        compute_metrics([], [])


def test_to_dict_round_trips_and_plot_writes_a_png(tmp_path):
    m = compute_metrics([0, 1, 2, 2], [0, 1, 2, 1])
    d = m.to_dict()
    assert d["confusion"] == [[1, 0, 0], [0, 1, 0], [0, 1, 1]]
    assert d["confusion_normalized"][2] == [0.0, 0.5, 0.5]
    path = plot_confusion(np.array(m.confusion), tmp_path / "cm.png", title="t")
    with Image.open(path) as img:
        assert img.format == "PNG" and img.size[0] > 100
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind
