"""Phases and the conversion between volume and mass fractions (paper Sec. 3).

With rest densities ``rho_k`` the mixture rest density is ``rho0 = sum_k alpha_k rho_k`` and the
mass fractions are ``c_k = alpha_k rho_k / rho0``. Both conversions work for any number of phases;
the phase axis is always the last one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Phases:
    """The phases of a multi-fluid simulation.

    Attributes:
        names: Phase names, e.g. ``("water", "air")``. Tuple of K str, unique.
        rest_density: Rest density of each phase, shape (K,), float64, kg/m^3, all > 0.
        gas: Index of the gas phase into ``names``.
    """

    names: tuple[str, ...]
    rest_density: np.ndarray
    gas: int

    def __post_init__(self) -> None:
        rho = np.asarray(self.rest_density, dtype=np.float64)
        object.__setattr__(self, "rest_density", rho)
        object.__setattr__(self, "names", tuple(self.names))
        if len(self.names) < 2:
            raise ValueError(f"phases: need at least two phases, got {list(self.names)}")
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"phases: names must be unique, got {list(self.names)}")
        if rho.shape != (len(self.names),):
            raise ValueError(
                f"phases: rest_density has shape {rho.shape}, expected ({len(self.names)},)"
            )
        if not np.all(np.isfinite(rho)) or np.any(rho <= 0):
            raise ValueError(f"phases: rest densities must be finite and > 0, got {rho.tolist()}")
        if not 0 <= self.gas < len(self.names):
            raise ValueError(f"phases: gas index {self.gas} is not in 0..{len(self.names) - 1}")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Phases):
            return NotImplemented
        return (
            self.names == other.names
            and self.gas == other.gas
            and np.array_equal(self.rest_density, other.rest_density)
        )

    def __hash__(self) -> int:
        return hash((self.names, self.gas, self.rest_density.tobytes()))

    @classmethod
    def two_phase(
        cls,
        liquid: str = "water",
        gas: str = "air",
        liquid_density: float = 1000.0,
        gas_density: float = 1.2,
    ) -> Phases:
        """A liquid-gas pair, liquid first (index 0), gas second (index 1)."""
        return cls((liquid, gas), np.array([liquid_density, gas_density]), 1)

    @property
    def gas_name(self) -> str:
        """Name of the gas phase."""
        return self.names[self.gas]

    @property
    def gas_density(self) -> float:
        """Rest density of the gas phase, kg/m^3."""
        return float(self.rest_density[self.gas])

    def to_dict(self) -> dict:
        """JSON-serialisable form (used in cache metadata)."""
        return {
            "names": list(self.names),
            "rest_density": self.rest_density.tolist(),
            "gas": self.names[self.gas],
        }

    @classmethod
    def from_dict(cls, d: dict) -> Phases:
        """Inverse of :meth:`to_dict`."""
        names = tuple(d["names"])
        if d["gas"] not in names:
            raise ValueError(f"phases: gas {d['gas']!r} is not one of {list(names)}")
        return cls(names, np.asarray(d["rest_density"], dtype=np.float64), names.index(d["gas"]))


def mixture_density(alpha: np.ndarray, rest_density: np.ndarray) -> np.ndarray:
    """Mixture rest density ``rho0 = sum_k alpha_k rho_k``.

    Args:
        alpha: Volume fractions, shape (..., K), dimensionless.
        rest_density: Phase rest densities, shape (K,), kg/m^3.

    Returns:
        Shape (...), kg/m^3.
    """
    return np.asarray(alpha, dtype=np.float64) @ np.asarray(rest_density, dtype=np.float64)


def mass_fractions(alpha: np.ndarray, rest_density: np.ndarray) -> np.ndarray:
    """Mass fractions ``c_k = alpha_k rho_k / sum_j alpha_j rho_j`` from volume fractions.

    Args:
        alpha: Volume fractions, shape (..., K), each row summing to 1.
        rest_density: Phase rest densities, shape (K,), kg/m^3.

    Returns:
        Mass fractions, shape (..., K), each row summing to 1.
    """
    partial = np.asarray(alpha, dtype=np.float64) * np.asarray(rest_density, dtype=np.float64)
    return _rows_summing_to_one(partial)


def volume_fractions(c: np.ndarray, rest_density: np.ndarray) -> np.ndarray:
    """Volume fractions ``alpha_k = (c_k / rho_k) / sum_j (c_j / rho_j)``, the inverse of
    :func:`mass_fractions`: from mass fractions ``c`` (shape (..., K), each row summing to 1) and
    the phase rest densities (shape (K,), kg/m^3), the shape of ``c``, each row summing to 1.
    """
    specific = np.asarray(c, dtype=np.float64) / np.asarray(rest_density, dtype=np.float64)
    return _rows_summing_to_one(specific)


def _rows_summing_to_one(x: np.ndarray) -> np.ndarray:
    """``x`` divided by its sum over the last axis (phase weights -> fractions)."""
    return x / x.sum(axis=-1, keepdims=True)


def gas_mass_fraction_two_phase(
    alpha_g: np.ndarray, liquid_density: np.ndarray | float, gas_density: np.ndarray | float
) -> np.ndarray:
    """Gas mass fraction of a liquid-gas pair, ``c_g = a rho_g / (a rho_g + (1 - a) rho_l)``.

    The densities may be per-sample arrays (a compressible gas whose density varies with pressure).

    Args:
        alpha_g: Gas volume fraction, any shape.
        liquid_density: Liquid density, scalar or the shape of ``alpha_g``, kg/m^3.
        gas_density: Gas density, scalar or the shape of ``alpha_g``, kg/m^3.

    Returns:
        Gas mass fraction, the shape of ``alpha_g``.
    """
    a = np.asarray(alpha_g, dtype=np.float64)
    gas = a * np.asarray(gas_density, dtype=np.float64)
    return gas / (gas + (1.0 - a) * np.asarray(liquid_density, dtype=np.float64))
