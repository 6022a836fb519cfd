"""The number formats that ``jpal`` and the dashboard share (app.services.analysis.reports)."""

import math

import pytest

from app.services.analysis import reports
from app.services.analysis.summary_statistics import summarize


@pytest.mark.parametrize("value", [None, math.nan])
def test_a_missing_number_is_written_as_the_missing_mark_given(value):
    assert reports.format_number(value) == reports.MISSING
    assert reports.format_number(value, missing="nan") == "nan"


def test_numbers_have_the_digits_asked_for():
    assert reports.format_number(2 / 3) == "0.67"
    assert reports.format_number(2 / 3, digits=3) == "0.667"


def test_a_summary_reads_the_same_as_its_parts():
    summary = summarize([1.0, 2.0, 4.0])
    assert summary.ci95 is not None
    mean, sd = reports.format_number(summary.mean), reports.format_number(summary.sd)
    assert reports.format_summary(summary) == f"{mean} ± {sd}"
    low, high = (reports.format_number(x) for x in summary.ci95)
    assert reports.format_summary_interval(summary) == f"[{low}, {high}]"


def test_an_empty_sample_and_a_single_value_have_no_summary_or_interval():
    assert reports.format_summary(summarize([])) == reports.MISSING
    assert reports.format_summary_interval(summarize([3.0])) == reports.MISSING
    assert reports.format_interval(None, missing="-") == "-"


def test_p_values_below_a_thousandth_are_not_written_as_zero():
    assert reports.format_p_value(0.0004) == "< 0.001"
    assert reports.format_p_value(0.0123) == "0.012"
    assert reports.format_p_value(None) == reports.MISSING
