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


def test_the_speed_probe_times_each_part_of_a_fixed_workload():
    """benchmarks/machine_speed.py: three parts, each a median of positive wall times, summed; more
    repeats of the same workload give the same kind of figure (not a count of repeats)."""
    from benchmarks.machine_speed import speed_probe
    p = speed_probe(repeats=3)
    parts = ("python_ms", "memory_ms", "compute_ms")
    assert all(p[k] > 0 for k in parts)
    assert p["probe_ms"] == pytest.approx(sum(p[k] for k in parts), abs=2e-3)
    q = speed_probe(repeats=7)
    assert q["probe_ms"] < 10 * p["probe_ms"] and p["probe_ms"] < 10 * q["probe_ms"]
