"""The shared argparse types: bounds, NaN and text refused with one-line reasons."""
import argparse
import math

import pytest

from renderer.arg_types import float_range, int_range


def test_int_range_bounds_and_messages():
    count = int_range(1, 1000)
    assert count("7") == 7 and count("1000") == 1000
    with pytest.raises(argparse.ArgumentTypeError, match="must be a positive integer, got '0'"):
        count("0")
    with pytest.raises(argparse.ArgumentTypeError, match="more than the largest accepted, 1,000"):
        count("1001")
    with pytest.raises(argparse.ArgumentTypeError, match="must be a positive integer, got 'many'"):
        count("many")
    seed = int_range(0, 2 ** 32 - 1)
    assert seed("0") == 0
    with pytest.raises(argparse.ArgumentTypeError, match="0 or a positive integer"):
        seed("-1")
    with pytest.raises(argparse.ArgumentTypeError):
        seed("9" * 5000)                                   # longer than int() allows: still one message
    assert int_range(5, 9)("6") == 6
    with pytest.raises(argparse.ArgumentTypeError, match="an integer from 5 to 9"):
        int_range(5, 9)("4")


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "0", "-1", "10.5", "x"])
def test_float_range_refuses_non_finite_and_out_of_range(text):
    lr = float_range(0.0, 10.0, lo_open=True)
    with pytest.raises(argparse.ArgumentTypeError):
        lr(text)


def test_float_range_accepts_its_bounds():
    frac = float_range(0.0, 1.0)
    assert frac("0") == 0.0 and frac("1") == 1.0 and math.isclose(frac("0.25"), 0.25)
    assert float_range(0.0, 10.0, lo_open=True)("10") == 10.0
