"""The heading lag of the offset point P along a path of varying curvature (past the paper).

Derivation. Let the tracking point P (eq. 15, a distance d ahead of the axle midpoint P_o)
move along the path at arc length s with speed ṡ, the path's tangent heading being θ(s)
and its curvature κ(s) = dθ/ds. The body heading is φ = θ − e₃* (e₃*: the lag of the body
behind the tangent, the e₃ of eq. 19 when P is exactly on the reference). P's velocity,
from eq. 15 and the unicycle constraint, is v (cos φ, sin φ) + d ω (−sin φ, cos φ); for P to
move along the tangent it must equal ṡ (cos θ, sin θ). In the body frame the tangent lies at
the angle e₃*, so

.. math:: v = ṡ \\cos e_3^*,\\qquad d\\,ω = ṡ \\sin e_3^*.

And ω = φ̇ = θ̇ − ė₃* = ṡ κ − ṡ de₃*/ds; with d ω = ṡ sin e₃*:

.. math:: \\frac{de_3^*}{ds} = κ(s) - \\frac{\\sin e_3^*}{d}.

On an arc of radius R the fixed point is sin e₃* = d/R (the 17° of the paper's Fig. 4), which
exists only for R > d; the lag relaxes towards it over a distance of about d (the equation is
stable: ∂/∂e of the right-hand side is −cos e₃*/d < 0 for |e₃*| < 90°). At a step from line to
arc e₃* is continuous, and so is the turn rate the robot needs, ω* = ṡ sin e₃*/d: eq. 23 fed
with ω_r = ṡ κ instead asks for the arc's whole turn rate at once, and the offset point
swings off the path while e₂ builds up to cancel the excess (the curvature transient).

The lag is a pure function of the path and d: :func:`heading_lag_profile` integrates it once
per path, from the steady lag of the starting curvature; :func:`with_heading_lag` puts it
into the reference state, where the kinematic law (control/laws.py) turns it into its
feed-forward ω_r − ė₃* and its heading term sin(e₃ − e₃*). The law also reads an along-track
error through the lag (with the body e₃* off the tangent, P behind R on the path shows as
e₂ = δ sin e₃* in eq. 19's body frame): its docstring derives those terms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from wmrtrack.control.path import ReferencePath
from wmrtrack.control.types import ReferenceState

# |κ| d is clipped to this below 1 before integrating: for R ≤ d there is no steady lag (P
# cannot follow such an arc with the body behind it) and the lag would wind up without bound
MAX_KAPPA_D = 0.95
MAX_STEP_FRACTION = 0.05  # RK4 sub-steps no longer than this fraction of d


def heading_lag_slope(kappa_1pm: float, lag_rad: float, d_m: float) -> float:
    """de₃*/ds = κ − sin(e₃*)/d [rad/m], the offset point's own dynamics (module docstring)."""
    return kappa_1pm - math.sin(lag_rad) / d_m


@dataclass(frozen=True)
class HeadingLagProfile:
    """e₃*(s) at the path's samples: ``s_m`` (N,), ``lag_rad`` (N,), and the curvature used
    on each segment (``kappa_1pm`` (N,), entry i+1 for the segment from sample i to i+1, as
    :meth:`ReferencePath.at` takes it), clipped as MAX_KAPPA_D says."""

    s_m: np.ndarray
    lag_rad: np.ndarray
    kappa_1pm: np.ndarray
    point_offset_m: float


def heading_lag_profile(path: ReferencePath, d_m: float) -> HeadingLagProfile:
    """Integrate de₃*/ds = κ − sin(e₃*)/d along ``path`` (RK4, κ constant on each segment),
    from the steady lag asin(κ(0) d) of the starting curvature."""
    if not (math.isfinite(d_m) and d_m > 0.0):
        raise ValueError(f"the heading lag needs a point offset d > 0, got {d_m!r}")
    s = path.arc_lengths_m
    k_lim = MAX_KAPPA_D / d_m
    kappa = np.clip(path.curvatures_1pm, -k_lim, k_lim)
    lag = np.empty(len(s))
    e = math.asin(float(kappa[0]) * d_m)
    lag[0] = e
    h_max = MAX_STEP_FRACTION * d_m
    for i in range(len(s) - 1):
        k = float(kappa[i + 1])
        length = float(s[i + 1] - s[i])
        n = max(1, math.ceil(length / h_max))
        h = length / n
        for _ in range(n):
            a = heading_lag_slope(k, e, d_m)
            b = heading_lag_slope(k, e + 0.5 * h * a, d_m)
            c = heading_lag_slope(k, e + 0.5 * h * b, d_m)
            f = heading_lag_slope(k, e + h * c, d_m)
            e += h * (a + 2.0 * b + 2.0 * c + f) / 6.0
        lag[i + 1] = e
    return HeadingLagProfile(s, lag, kappa, d_m)


def heading_lag_at(profile: HeadingLagProfile, s_m: float) -> tuple[float, float]:
    """(e₃*, de₃*/ds) at arc length ``s_m`` (clamped to the path), interpolated linearly
    between samples; the slope from the lag's equation with the segment's curvature."""
    s = profile.s_m
    x = min(max(s_m, float(s[0])), float(s[-1]))
    i = int(np.searchsorted(s, x, side="right")) - 1
    i = min(max(i, 0), len(s) - 2)
    a = (x - s[i]) / (s[i + 1] - s[i])
    lag = float(profile.lag_rad[i] + a * (profile.lag_rad[i + 1] - profile.lag_rad[i]))
    return lag, heading_lag_slope(float(profile.kappa_1pm[i + 1]), lag, profile.point_offset_m)


def with_heading_lag(ref: ReferenceState, profile: HeadingLagProfile) -> ReferenceState:
    """``ref`` with the heading lag at its arc length and the lag's time derivatives.

    ė₃* = ṡ e₃*′ and ë₃* = s̈ e₃*′ + ṡ² e₃*″ with e₃*″ = −cos(e₃*) e₃*′/d between curvature
    steps (the impulse of κ′ at a step is not fed forward, as ω̇_r's is not). The turn rate
    the law feeds forward, ω_r − ė₃*, is then ṡ sin(e₃*)/d: continuous across a curvature step.
    """
    lag, slope = heading_lag_at(profile, ref.s_m)
    v, a = ref.speed_mps, ref.accel_mps2
    curl = -math.cos(lag) * slope / profile.point_offset_m
    return replace(
        ref,
        heading_lag_rad=lag,
        heading_lag_rate_radps=v * slope,
        heading_lag_accel_radps2=a * slope + v * v * curl,
    )
