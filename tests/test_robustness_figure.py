"""The robustness study's heat-maps (`uavqirl.reporting.figures.sensitivity`): one panel per learner
and formulation, every value written in its cell, the default outlined, one colour scale."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import AxesImage
from matplotlib.patches import Rectangle

from uavqirl.reporting.figures.sensitivity import HeatMap, sensitivity_heatmaps, tick_label
from uavqirl.studies.robustness_report import heatmaps


def panel(algorithm: str, formulation: str, values: list[list[float | None]],
          default: tuple[int, int] | None = (1, 1)) -> HeatMap:
    return HeatMap(algorithm=algorithm, formulation=formulation, row_name="k",
                   row_values=(0.001, 0.01, 0.1), column_name="alpha",
                   column_values=(5e-05, 0.0005, 0.005),
                   values=tuple(tuple(r) for r in values), default=default)


VALUES = [[0.1, 0.2, 0.3], [0.4, 0.5, None], [0.7, 0.8, 0.96]]


def test_each_panel_shows_its_values_its_default_and_the_shared_scale() -> None:
    maps = [panel("qlearning-egreedy", "paper", VALUES, (2, 0)),
            panel("qirl", "paper", VALUES), panel("qirl", "arrive", VALUES, None)]
    fig = sensitivity_heatmaps(maps)
    axes = [ax for ax in fig.get_axes() if ax.get_images()]
    assert len(axes) == 3  # the fourth slot (ε-greedy, arrive) is empty
    images = {im.get_gid(): im for ax in axes for im in ax.get_images()}
    assert set(images) == {"heatmap:qirl:paper", "heatmap:qlearning-egreedy:paper",
                           "heatmap:qirl:arrive"}
    for im in images.values():
        assert isinstance(im, AxesImage)
        assert im.get_clim() == (0.0, 1.0)  # one colour scale for all
        data = np.ma.filled(im.get_array().astype(float), np.nan)
        assert np.isnan(data[1, 2])
        assert data[2, 0] == 0.7
    # QiRL first (the registry's order), formulations as rows
    titles = [ax.get_title() for ax in fig.get_axes() if ax.get_images()]
    assert titles[0].startswith("QiRL")
    assert titles[0].endswith("paper")
    for ax in axes:
        texts = [t.get_text() for t in ax.texts if t.get_gid() == "value"]
        assert texts == ["0.10", "0.20", "0.30", "0.40", "0.50", "–", "0.70", "0.80", "0.96"]
        assert [t.get_text() for t in ax.get_xticklabels()] == ["5e-5", "0.0005", "0.005"]
        assert [t.get_text() for t in ax.get_yticklabels()] == ["0.001", "0.01", "0.1"]
    outlines = {p.get_gid(): p for ax in axes for p in ax.patches
                if isinstance(p, Rectangle) and (p.get_gid() or "").startswith("default:")}
    assert set(outlines) == {"default:qirl:paper", "default:qlearning-egreedy:paper"}
    # the outline surrounds the default cell: column j, row i
    assert outlines["default:qlearning-egreedy:paper"].get_xy() == (-0.5, 1.5)
    assert outlines["default:qirl:paper"].get_xy() == (0.5, 0.5)


def test_no_panel_is_an_error() -> None:
    with pytest.raises(ValueError, match="no heat-map"):
        sensitivity_heatmaps([])


@pytest.mark.parametrize(("value", "text"), [(0.0005, "0.0005"), (5.00225e-05, "5e-5"),
                                             (3.1622, "3.16"), (100.0, "100"), (31.62, "31.6"),
                                             (0.5754, "0.575"), (1.0, "1"), (0.000158, "0.000158"),
                                             (1.5802e-05, "1.58e-5"), (0.119, "0.119"),
                                             (1000.0, "1000"), (0.9693878, "0.969")])
def test_tick_labels_have_three_significant_digits(value: float, text: str) -> None:
    assert tick_label(value) == text


def test_the_study_gives_one_heatmap_per_learner_of_the_rule_and_formulation() -> None:
    grid = {"explore": "k", "explore_values": [0.001, 0.01, 0.1],
            "alpha_values": [5e-05, 0.0005, 0.005], "medians": VALUES, "default": (1, 1)}
    analysis = {"table": {"paper": {"qirl": {"grid": grid},
                                    "qirl-grover": {"grid": grid},
                                    "qlearning-egreedy": {"grid": None}}}}
    maps = heatmaps(analysis)
    assert [(m.algorithm, m.formulation) for m in maps] == [("qirl", "paper")]
    m = maps[0]
    assert (m.row_name, m.column_name, m.default) == ("k", "alpha", (1, 1))
    assert m.values[2][2] == 0.96
    assert m.values[1][2] is None  # a setting without runs stays empty
