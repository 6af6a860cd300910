"""``make bench``'s comparison (tools/bench_compare.py): medians, spreads and the
noise-aware verdicts, on made-up runs with known answers."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tools.bench_compare import compare, medians  # noqa: E402


def test_medians_and_spreads():
    runs = [{"a": 10.0, "s": {"b": 1.0}}, {"a": 12.0, "s": {"b": 1.0}}, {"a": 11.0, "s": {"b": 4.0}}]
    m = medians(runs, ["a", "s.b", "missing"])
    assert m["a"]["median"] == 11.0 and m["a"]["spread"] == pytest.approx(1.0 / 11.0)
    assert m["s.b"]["median"] == 1.0 and m["s.b"]["spread"] == 0.0
    assert "missing" not in m


def test_verdicts_respect_the_noise():
    base = {"p": {"t": {"median": 100.0, "spread": 0.01}}}
    steady = {"p": {"t": {"median": 130.0, "spread": 0.01}}}
    assert compare(steady, base)[0][-1] == "slower"          # +30 % past max(10 %, 3 x 1 %)
    noisy = {"p": {"t": {"median": 130.0, "spread": 0.15}}}
    assert compare(noisy, base)[0][-1] == "same"             # within 3 x 15 %
    assert compare({"p": {"t": {"median": 80.0, "spread": 0.0}}}, base)[0][-1] == "faster"
    assert compare({"p": {"t": {"median": 105.0, "spread": 0.0}}}, base)[0][-1] == "same"
    assert compare({"q": {"t": {"median": 1.0, "spread": 0.0}}}, base)[0][-1] == "new"
