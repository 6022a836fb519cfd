import re

import numpy as np
import pytest

from app.core.gridworld import DEFAULT_MAP
from app.services.analysis import plots


def assert_svg(document: str) -> None:
    assert document.startswith("<?xml") and "<svg" in document and document.rstrip().endswith("</svg>")


def test_box_plot_is_an_svg_document_with_one_box_per_group():
    svg = plots.box_plot({"parenting": [3, 4, 8], "jpal": [1, 2], "jpal-ha": [0, 0, 1]}, "deaths", "deaths")
    assert_svg(svg)
    for label in ("parenting", "jpal", "jpal-ha"):
        assert label in svg  # the tick labels are in the SVG's text comments
    assert plots.box_plot({"a": [1, 2]}, "t", "y") == plots.box_plot({"a": [1, 2]}, "t", "y")  # deterministic


def test_plots_of_no_data_say_so():
    for svg in (plots.box_plot({}, "t", "y"), plots.line_plot({"s": []}, "t", "x", "y"), plots.response_time_plot({})):
        assert_svg(svg)
        assert "no data yet" in svg


def test_response_time_plot_handles_zero_times_on_its_log_scale():
    assert_svg(plots.response_time_plot({"pair": [0, 800, 1500], "hypothetical": [400], "episode_gate": [90, 120]}))


def test_query_heat_map_marks_the_terrain_and_counts():
    counts = np.zeros(DEFAULT_MAP.shape, dtype=int)
    counts[1, 5] = 17
    svg = plots.query_heat_map(counts, DEFAULT_MAP)
    assert_svg(svg)
    assert re.search(r"\b17\b", svg)


@pytest.mark.parametrize("sessions", [1, 20])
def test_line_plot_draws_one_line_per_series(sessions):
    series = {f"#{i}": [(1.0, -10.0 + i), (2.0, 42.0)] for i in range(sessions)}
    svg = plots.line_plot(series, "progress", "episode", "return")
    assert_svg(svg)
    assert svg.count('id="line2d_') >= sessions
