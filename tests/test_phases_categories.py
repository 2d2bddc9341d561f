"""Fraction conversions (any number of phases) and the bubble categories of Sec. 3.1."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vfbubbles import BubbleKind, Phases, categorize, mass_fractions, volume_fractions
from vfbubbles.core.phases import gas_mass_fraction_two_phase, mixture_density


def random_alpha(seed: int, n: int, k: int) -> np.ndarray:
    a = np.random.default_rng(seed).uniform(0, 1, (n, k))
    return a / a.sum(axis=1, keepdims=True)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 10**6), st.integers(2, 5))
def test_mass_volume_round_trip_any_phase_count(seed, k):
    rho = np.random.default_rng(seed + 1).uniform(0.5, 3000, k)
    alpha = random_alpha(seed, 20, k)
    c = mass_fractions(alpha, rho)
    np.testing.assert_allclose(c.sum(axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(volume_fractions(c, rho), alpha, rtol=1e-10, atol=1e-13)
    # c_k rho0 = alpha_k rho_k, the definition
    np.testing.assert_allclose(c * mixture_density(alpha, rho)[:, None], alpha * rho, rtol=1e-12)


def test_two_phase_formula_matches_general():
    alpha_g = np.linspace(0, 1, 11)
    rho = np.array([1000.0, 1.2])
    general = mass_fractions(np.stack([1 - alpha_g, alpha_g], axis=1), rho)[:, 1]
    np.testing.assert_allclose(
        gas_mass_fraction_two_phase(alpha_g, 1000.0, 1.2), general, rtol=1e-12
    )
    # high density ratio: alpha_g = 0.95 still has a small gas mass fraction (Sec. 3.1)
    assert gas_mass_fraction_two_phase(0.95, 1000.0, 1.2) < 0.03


def test_phases_validation_and_round_trip():
    p = Phases(("oil", "water", "air"), np.array([900.0, 1000.0, 1.2]), 2)
    assert Phases.from_dict(p.to_dict()) == p
    assert Phases.from_dict(p.to_dict()) != Phases.two_phase()
    assert p.gas_name == "air"
    with pytest.raises(ValueError, match="unique"):
        Phases(("a", "a"), np.array([1.0, 2.0]), 1)
    with pytest.raises(ValueError, match="> 0"):
        Phases(("a", "b"), np.array([1.0, -2.0]), 1)
    with pytest.raises(ValueError, match="gas"):
        Phases.from_dict({"names": ["a", "b"], "rest_density": [1, 2], "gas": "c"})


unit = st.floats(0, 1, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, 30, elements=unit), arrays(np.float64, 30, elements=unit), unit, unit)
def test_categorize_rules(alpha_g, c_g, theta1, theta2):
    kind = categorize(alpha_g, c_g, theta1, theta2)
    assert kind.dtype == np.int8
    np.testing.assert_array_equal(kind == BubbleKind.LARGE, c_g >= theta2)
    np.testing.assert_array_equal(kind == BubbleKind.SMALL, (alpha_g < theta1) & (c_g < theta2))
    np.testing.assert_array_equal(kind == BubbleKind.MEDIUM, (alpha_g >= theta1) & (c_g < theta2))


def test_categorize_examples():
    kind = categorize(np.array([0.05, 0.5, 0.999]), np.array([1e-4, 1e-3, 0.5]), 0.3, 0.1)
    assert [BubbleKind(k).label for k in kind] == ["small", "medium", "large"]
    with pytest.raises(ValueError, match="shape"):
        categorize(np.zeros(3), np.zeros(4), 0.3, 0.1)
