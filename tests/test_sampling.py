"""The samplers (daynight_aug.sampling) and their portable float64 math (daynight_aug.portable_math).

The math is checked against libm within a few float64 ulp (never exactly: libm's last bit is
what differs between CPUs); the distributions with fixed seeds and tolerances of 5 standard
errors of the sample size. That the bits do not depend on the CPU is tests/test_cross_cpu.py's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from daynight_aug import portable_math, sampling
from conftest import generator

N = 40_000  # draws per statistical check: 5 standard errors of a frequency are <= 0.0125


def _ulps(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.max(np.abs(got - want) / np.spacing(np.abs(want))))


def test_exp_and_log_are_within_two_float64_ulp_of_libm():
    x = np.linspace(-700.0, 700.0, 20_001)
    assert _ulps(portable_math.exp(x), np.array([math.exp(v) for v in x])) <= 2
    y = np.exp(np.linspace(-700.0, 700.0, 20_001))
    want = np.array([math.log(v) for v in y])
    away_from_1 = np.abs(want) > 1e-3  # near log 1 = 0 the error is absolute
    assert _ulps(portable_math.log(y)[away_from_1], want[away_from_1]) <= 2
    assert np.max(np.abs(portable_math.log(y) - want)) < 4e-16 * np.maximum(1.0, np.abs(want)).max()


def test_cos_and_sin_are_within_float64_rounding_of_libm():
    angle = np.linspace(-40.0, 40.0, 20_001)
    cos, sin = portable_math.cos_sin(angle)
    bound = 1e-15 + 2.5e-16 * np.abs(angle)  # angle / (2 pi) rounds to 2**-53 relative
    assert np.all(np.abs(cos - np.cos(angle)) < bound) and np.all(np.abs(sin - np.sin(angle)) < bound)
    quarter_turns = np.arange(-8, 9) / 4  # exact quadrant boundaries
    cos, sin = portable_math.cos_sin_turns(quarter_turns)
    assert np.array_equal(np.abs(cos) + np.abs(sin), np.ones(17))



@pytest.mark.parametrize("name", ["exp", "log", "cos_sin_turns", "cos_sin"])
def test_small_inputs_computed_as_python_floats_give_numpy_s_bits(name):
    """Inputs of at most SCALAR_MAX values take the Python-float path: the same bits as the
    numpy path that larger inputs take (the same IEEE operations, in the same order)."""
    rng = np.random.default_rng(0)
    edges = {"exp": [-745.0, -708.5, 0.0, -0.0, 0.5 * math.log(2), 709.0], "log": [5e-324, 1e-310, 0.5, math.sqrt(0.5), 1.0, 1.7e308],
             "cos_sin_turns": [-2.0, -0.375, -0.125, 0.0, 0.125, 0.25], "cos_sin": [-math.pi, 0.0, 1e-300, math.pi / 2, math.pi, 40.0]}[name]
    draws = {"exp": rng.uniform(-745, 709, 4000), "log": np.exp(rng.uniform(-700, 700, 4000)),
             "cos_sin_turns": rng.uniform(-1e6, 1e6, 4000), "cos_sin": rng.uniform(-100, 100, 4000)}[name]
    x = np.concatenate([edges, draws, np.full(2, 710.0 if name == "exp" else 2.0)])  # 710: exp overflows to inf
    fn, chunk = getattr(portable_math, name), portable_math.SCALAR_MAX
    with np.errstate(over="ignore"):
        whole = np.array(fn(x)).reshape(-1, x.size)  # numpy path (more than SCALAR_MAX values)
        small = np.concatenate([np.array(fn(x[i:i + chunk])).reshape(-1, min(chunk, x.size - i)) for i in range(0, x.size, chunk)], axis=1)
    assert np.array_equal(whole.view(np.int64), small.view(np.int64))
    assert np.array(fn(x[0])).shape == np.array(fn(x[:1])).shape[:-1]  # a 0-dim input stays 0-dim

def test_unit_uniforms_are_odd_multiples_of_2_pow_minus_53_inside_0_1():
    u = sampling.unit_uniform((4, N // 4), generator(0))
    assert u.shape == (4, N // 4) and u.dtype == np.float64
    assert u.min() > 0.0 and u.max() < 1.0
    k = u * 2.0**53
    assert np.array_equal(k, np.round(k)) and np.all(k % 2 == 1)
    assert abs(u.mean() - 0.5) < 5 * math.sqrt(1 / 12 / N)


def test_draws_follow_the_generator_and_the_global_seed():
    assert torch.equal(sampling.uniform((2.0, 3.0), 5, generator(1)), sampling.uniform((2.0, 3.0), 5, generator(1)))
    assert not torch.equal(sampling.uniform((2.0, 3.0), 5, generator(1)), sampling.uniform((2.0, 3.0), 5, generator(2)))
    torch.manual_seed(4)
    first = sampling.normal(5)
    torch.manual_seed(4)
    assert torch.equal(sampling.normal(5), first)


def test_uniform_and_log_uniform_stay_in_their_bounds_with_the_right_law():
    u = sampling.uniform((2.0, 3.0), N, generator(3))
    assert u.dtype == torch.float32 and u.min() >= 2.0 and u.max() <= 3.0
    assert abs(float(u.double().mean()) - 2.5) < 5 * math.sqrt(1 / 12 / N)
    flipped = sampling.uniform((1.0, 0.0), N, generator(3))  # 1 - U: never 0
    assert flipped.min() > 0.0 and flipped.max() <= 1.0
    x = sampling.log_uniform((0.01, 100.0), N, generator(5), torch.float64)
    assert x.dtype == torch.float64 and x.min() >= 0.01 and x.max() <= 100.0
    fraction = (torch.log(x) - math.log(0.01)) / (math.log(100.0) - math.log(0.01))  # U(0, 1)
    assert abs(float(fraction.mean()) - 0.5) < 5 * math.sqrt(1 / 12 / N)
    assert abs(float((fraction < 0.25).double().mean()) - 0.25) < 5 * math.sqrt(0.25 * 0.75 / N)


def test_normal_draws_have_the_moments_and_tails_of_a_gaussian():
    z = sampling.normal(N, generator(6), mean=0.8, std=0.1, dtype=torch.float64)
    s = (z - 0.8) / 0.1
    assert abs(float(s.mean())) < 5 / math.sqrt(N)
    assert abs(float(s.var()) - 1) < 5 * math.sqrt(2 / N)
    p = 2 * (1 - 0.5 * (1 + math.erf(2 / math.sqrt(2))))  # P(|Z| > 2)
    assert abs(float((s.abs() > 2).double().mean()) - p) < 5 * math.sqrt(p * (1 - p) / N)
    assert sampling.normal((2, 3), generator(6)).shape == (2, 3)


@pytest.mark.parametrize("probability", [0.0, 0.3, 1.0])
def test_bernoulli_fires_with_its_probability(probability):
    fired = sampling.bernoulli(probability, N, generator(7))
    assert fired.dtype == torch.bool
    assert abs(float(fired.double().mean()) - probability) <= 5 * math.sqrt(probability * (1 - probability) / N)


def test_categorical_picks_each_index_with_its_weight():
    weights = (0.30, 0.15, 0.35, 0.20)
    picks = sampling.categorical(weights, N, generator(8))
    assert picks.dtype == torch.int64 and picks.min() >= 0 and picks.max() <= 3
    counts = torch.bincount(picks, minlength=4).double() / N
    for got, p in zip(counts.tolist(), weights):
        assert abs(got - p) < 5 * math.sqrt(p * (1 - p) / N)
