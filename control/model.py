"""Robot parameters (Table 1) and the reduced dynamics of eq. 9–12.

Naming: the paper calls the wheel radius R in Table 1 and r in eq. 12/18, and uses R in the
text for the distance between the wheels. Here ``wheel_radius_m`` is r = 0.025 m and
``half_axle_m`` is b = 0.105 m (centre to wheel, eq. 18).

The paper also uses one symbol d for two lengths: the offset of the tracking point P ahead
of the axle (eq. 15) and the offset of the mass centre from the axle (eq. 12). Table 1
gives a single value, 0.08 m. They are separate fields here (``point_offset_m`` and
``com_offset_m``), both defaulting to Table 1's d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of the two-wheeled robot (Table 1 defaults)."""

    half_axle_m: float = 0.105  # b   [m]      axle midpoint to each wheel
    point_offset_m: float = 0.08  # d   [m]      P ahead of P_o, eq. 15
    com_offset_m: float = 0.08  # d   [m]      mass centre ahead of P_o, eq. 12
    wheel_radius_m: float = 0.025  # r   [m]      (Table 1 "R")
    body_mass_kg: float = 10.0  # m_c [kg]
    wheel_mass_kg: float = 1.0  # m_w [kg]     wheel with its motor
    wheel_inertia_axle_kgm2: float = 3.75e-4  # I_w [kg m^2] about the wheel axle
    body_inertia_kgm2: float = 0.2081  # I_c [kg m^2] about the vertical axis at the mass centre
    wheel_inertia_diam_kgm2: float = 4.96e-4  # I_m [kg m^2] wheel+motor about a diameter

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not math.isfinite(value):
                raise ValueError(f"robot parameter {name} must be finite, got {value!r}")
            positive = name not in ("point_offset_m", "com_offset_m")
            if positive and value <= 0.0:
                raise ValueError(f"robot parameter {name} must be > 0, got {value!r}")

    @property
    def mass_kg(self) -> float:
        """Total mass m = m_c + 2 m_w (eq. 12)."""
        return self.body_mass_kg + 2.0 * self.wheel_mass_kg

    @property
    def inertia_kgm2(self) -> float:
        """Total yaw inertia about P_o, I = m_c d² + 2 m_w b² + I_c + 2 I_m (eq. 12)."""
        return (
            self.body_mass_kg * self.com_offset_m**2
            + 2.0 * self.wheel_mass_kg * self.half_axle_m**2
            + self.body_inertia_kgm2
            + 2.0 * self.wheel_inertia_diam_kgm2
        )

    def scaled(self, mass_factor: float = 1.0, inertia_factor: float = 1.0) -> RobotParams:
        """A copy with body mass and inertias scaled (for plant/model mismatch studies)."""
        return replace(
            self,
            body_mass_kg=self.body_mass_kg * mass_factor,
            wheel_mass_kg=self.wheel_mass_kg * mass_factor,
            body_inertia_kgm2=self.body_inertia_kgm2 * inertia_factor,
            wheel_inertia_axle_kgm2=self.wheel_inertia_axle_kgm2 * inertia_factor,
            wheel_inertia_diam_kgm2=self.wheel_inertia_diam_kgm2 * inertia_factor,
        )


def inertia_matrix(p: RobotParams) -> np.ndarray:
    """M̄ of eq. 9 in (v, ω) coordinates, 2×2.

    Reflected wheel inertia adds 2 I_w / r² to the mass and 2 b² I_w / r² to the yaw
    inertia; with it, B̄⁻¹ M̄ is exactly the first matrix of eq. 12.
    """
    r, b, iw = p.wheel_radius_m, p.half_axle_m, p.wheel_inertia_axle_kgm2
    return np.array(
        [
            [p.mass_kg + 2.0 * iw / r**2, 0.0],
            [0.0, p.inertia_kgm2 + 2.0 * b**2 * iw / r**2],
        ]
    )


def coriolis_matrix(p: RobotParams, omega_radps: float) -> np.ndarray:
    """V̄(q, q̇) of eq. 9, 2×2: the centripetal coupling of a mass centre ahead of the axle.

    V̄ v = (−m_c d ω², m_c d ω v); with it, B̄⁻¹ V̄ v is the second term of eq. 12.
    """
    c = p.body_mass_kg * p.com_offset_m * omega_radps
    return np.array([[0.0, -c], [c, 0.0]])


def input_matrix(p: RobotParams) -> np.ndarray:
    """B̄ of eq. 9–10, 2×2: wheel torques (τ_R, τ_L) to generalised force and yaw moment."""
    r, b = p.wheel_radius_m, p.half_axle_m
    return np.array([[1.0, 1.0], [b, -b]]) / r


@dataclass(frozen=True)
class ReducedDynamics:
    """The constants of eq. 9 in (v, ω) form, precomputed once for fast integration.

    M̄ = diag(mass_v, inertia_w) (see :func:`inertia_matrix`), V̄ v = (−c ω², c ω v) with
    c = m_c d (see :func:`coriolis_matrix`), B̄ τ = ((τ_R + τ_L)/r, b (τ_R − τ_L)/r).
    """

    mass_v: float
    inertia_w: float
    coriolis: float
    wheel_radius_m: float
    half_axle_m: float

    @classmethod
    def from_params(cls, p: RobotParams) -> ReducedDynamics:
        m = inertia_matrix(p)
        return cls(
            float(m[0, 0]),
            float(m[1, 1]),
            p.body_mass_kg * p.com_offset_m,
            p.wheel_radius_m,
            p.half_axle_m,
        )
