"""Robot parameters (Table 1) and the reduced dynamics of eq. 9–12.

Naming: the paper calls the wheel radius R in Table 1 and r in eq. 12/18, and uses R in the
text for the distance between the wheels. Here ``wheel_radius_m`` is r = 0.025 m and
``half_axle_m`` is b = 0.105 m (centre to wheel, eq. 18).

The paper also uses one symbol d for two lengths: the offset of the tracking point P ahead
of the axle (eq. 15) and the offset of the mass centre from the axle (eq. 12). Table 1
gives a single value, 0.08 m. They are separate fields here (``point_offset_m`` and
``com_offset_m``), both defaulting to Table 1's d.

Past Table 1 (a real robot, measured by ``wmrtrack identify``): each wheel may have its own
radius (``wheel_radius_right_m`` / ``wheel_radius_left_m``, unset: ``wheel_radius_m``) and
its own friction, viscous and Coulomb, acting at the wheel (eq. 9's F̄, zero in Table 1).
Where both radii equal ``wheel_radius_m`` and the friction is zero, every formula below
computes exactly the figures it computed before these keys existed (bit for bit), so that
the paper's robot and every recording made with it behave as they did.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

FRICTION_FIELDS = (
    "viscous_right_nmsprad",
    "viscous_left_nmsprad",
    "coulomb_right_nm",
    "coulomb_left_nm",
)
# [rad/s] Coulomb friction is c·sign(ω); a sign that jumps at ω = 0 would make the simulated
# wheel chatter at standstill and the torque law with it, so every user of the friction
# model (plant, torque law, observer, identification) uses c·tanh(ω / this) instead
COULOMB_SMOOTHING_RADPS = 0.05


def smooth_sign(speed_radps: float) -> float:
    """sign(ω), smoothed over ±COULOMB_SMOOTHING_RADPS (see there)."""
    return math.tanh(speed_radps / COULOMB_SMOOTHING_RADPS)


def wheel_friction_nm(speed_radps: float, viscous_nmsprad: float, coulomb_nm: float) -> float:
    """Friction torque at one wheel, that wheel's share of eq. 9's F̄ (r·F̄ per wheel):
    τ_f = c_v ω + c_c sign(ω) (sign smoothed, :func:`smooth_sign`)."""
    return viscous_nmsprad * speed_radps + coulomb_nm * smooth_sign(speed_radps)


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
    wheel_radius_right_m: float | None = None  # r_R [m] (None: wheel_radius_m)
    wheel_radius_left_m: float | None = None  # r_L [m] (None: wheel_radius_m)
    viscous_right_nmsprad: float = 0.0  # [N·m/(rad/s)] viscous friction torque at the wheel
    viscous_left_nmsprad: float = 0.0
    coulomb_right_nm: float = 0.0  # [N·m] Coulomb friction torque at the wheel
    coulomb_left_nm: float = 0.0

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if value is None:
                continue
            if not math.isfinite(value):
                raise ValueError(f"robot parameter {name} must be finite, got {value!r}")
            if name in ("point_offset_m", "com_offset_m"):
                continue
            if name in FRICTION_FIELDS:
                if value < 0.0:
                    raise ValueError(f"robot parameter {name} must be ≥ 0, got {value!r}")
            elif value <= 0.0:
                raise ValueError(f"robot parameter {name} must be > 0, got {value!r}")

    @property
    def radius_right_m(self) -> float:
        """r_R [m]: ``wheel_radius_right_m``, else ``wheel_radius_m``."""
        r = self.wheel_radius_right_m
        return self.wheel_radius_m if r is None else r

    @property
    def radius_left_m(self) -> float:
        """r_L [m]: ``wheel_radius_left_m``, else ``wheel_radius_m``."""
        r = self.wheel_radius_left_m
        return self.wheel_radius_m if r is None else r

    @property
    def equal_radii(self) -> bool:
        """Both wheels of radius ``wheel_radius_m``: the formulas of the paper apply as printed."""
        return self.radius_right_m == self.wheel_radius_m == self.radius_left_m

    @property
    def has_friction(self) -> bool:
        return any(getattr(self, name) != 0.0 for name in FRICTION_FIELDS)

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
    inertia; with it, B̄⁻¹ M̄ is exactly the first matrix of eq. 12. With unequal radii each
    wheel reflects I_w / r_i², and the two differ by a coupling b I_w (1/r_R² − 1/r_L²)
    between v̇ and ω̇ (the off-diagonal entries; zero for the paper's robot).
    """
    rr, rl, b, iw = p.radius_right_m, p.radius_left_m, p.half_axle_m, p.wheel_inertia_axle_kgm2
    # iw/r² + iw/r² is 2·iw/r² exactly: equal radii give the printed figures bit for bit
    mass = p.mass_kg + (iw / rr**2 + iw / rl**2)
    yaw = p.inertia_kgm2 + (b**2 * iw / rr**2 + b**2 * iw / rl**2)
    coupling = b * iw * (1.0 / rr**2 - 1.0 / rl**2)
    return np.array([[mass, coupling], [coupling, yaw]])


def coriolis_matrix(p: RobotParams, omega_radps: float) -> np.ndarray:
    """V̄(q, q̇) of eq. 9, 2×2: the centripetal coupling of a mass centre ahead of the axle.

    V̄ v = (−m_c d ω², m_c d ω v); with it, B̄⁻¹ V̄ v is the second term of eq. 12.
    """
    c = p.body_mass_kg * p.com_offset_m * omega_radps
    return np.array([[0.0, -c], [c, 0.0]])


def input_matrix(p: RobotParams) -> np.ndarray:
    """B̄ of eq. 9–10, 2×2: wheel torques (τ_R, τ_L) to generalised force and yaw moment
    (each wheel's torque divided by its own radius)."""
    rr, rl, b = p.radius_right_m, p.radius_left_m, p.half_axle_m
    return np.array([[1.0 / rr, 1.0 / rl], [b / rr, -b / rl]])


@dataclass(frozen=True)
class ReducedDynamics:
    """The constants of eq. 9 in (v, ω) form, precomputed once for fast integration.

    M̄ = diag(mass_v, inertia_w) (see :func:`inertia_matrix`), V̄ v = (−c ω², c ω v) with
    c = m_c d (see :func:`coriolis_matrix`), B̄ τ = ((τ_R + τ_L)/r, b (τ_R − τ_L)/r).
    ``params`` keeps what the general case (unequal radii, friction) needs.
    """

    mass_v: float
    inertia_w: float
    coriolis: float
    wheel_radius_m: float
    half_axle_m: float
    coupling: float = 0.0  # off-diagonal of M̄ (unequal radii)
    params: RobotParams | None = None  # set when the general form is needed

    @classmethod
    def from_params(cls, p: RobotParams) -> ReducedDynamics:
        m = inertia_matrix(p)
        general = not p.equal_radii or p.has_friction
        return cls(
            float(m[0, 0]),
            float(m[1, 1]),
            p.body_mass_kg * p.com_offset_m,
            p.wheel_radius_m,
            p.half_axle_m,
            float(m[0, 1]),
            p if general else None,
        )
