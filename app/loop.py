"""The tracking loop shared by sim, live and replay: one outer step per camera frame, one
inner step per wheel-speed sample, and the safety supervisor around both.

Read top to bottom, a tick is: measurement in → health checks → phase → control law →
motor link → log. Time is always passed in (simulated, wall or logged).

Camera latency (DESIGN.md, "Time and latency"): a pose is dated at its exposure and reaches
the loop tens of milliseconds later. With ``estimator.delay_compensation`` the loop keeps
the wheels' odometry of the last ``estimator.odometry_horizon_s`` and carries the latest
pose from its capture time to the present (control/odometry.py) before the kinematic law
sees it; with ``estimator.outer_at_telemetry_rate`` that law runs on every wheel-speed
sample on the freshly carried pose, else once per frame. Without compensation the law acts
on the pose as measured, against the reference at the pose's capture time.

The run begins when the first pose arrives (R starts moving then); until then the board is
armed and held still. ``marker_lost`` means no pose has *arrived* for
``safety.marker_timeout_s``: the pose in use may be up to latency + timeout old.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any

from wmrtrack.app.config import Config, wheel_speed_limit_radps
from wmrtrack.app.odometry_buffer import OdometryBuffer
from wmrtrack.app.peers import PEER_GAINS, peer_gains
from wmrtrack.app.wheel_speed import TwistObserver
from wmrtrack.control.controllers import kanayama_law, rpp_law, stanley_law
from wmrtrack.control.excitation import (
    Excitation,
    MultiSine,
    distance_from_start_m,
    excitation_torque,
    hold_torque,
)
from wmrtrack.control.heading_lag import heading_lag_profile, with_heading_lag
from wmrtrack.control.laws import tracking_point, twist_from_wheel_speeds
from wmrtrack.control.odometry import OdometryError
from wmrtrack.control.path import ReferencePath
from wmrtrack.control.reference import reference_at, time_to_stop
from wmrtrack.control.saturation import limit_torques
from wmrtrack.control.tracker import STOP_COMMAND, OuterCommand, inner_step, limited, outer_step
from wmrtrack.control.types import Pose, ReferenceState, Torques, Twist, WheelSpeeds
from wmrtrack.drivers.interfaces import MotorLink, Telemetry

NAN = float("nan")
FOLLOWERS = frozenset({"rpp", "stanley"})  # laws that follow the path without R
FOLLOWER_END_M = 0.002  # [m] a follower's closest point this near the end has arrived
END_TURN_RATE_RADPS = 0.05  # [rad/s] at the path end the robot counts as still below this
# [s] how far the board's clock may run ahead of the host's between two believed samples.
# Their arrival is late by the host's scheduling, not early, so board time can only lead by
# the jitter of one arrival (ms); a lying clock was believed at any lead (+2000 s in 5 ms,
# or a jump back of 3000 s, which the link's unwrapping of the 32-bit µs counter reads as
# +1295 s). The board's crystal drifts ~1e-4 s per second, far below this.
MAX_BOARD_CLOCK_LEAD_S = 0.5
# the stop reasons that are the supervisor protecting the robot (a command exits 5 on them),
# as opposed to the run ending (path_end, duration) or being ended (signals, exceptions)
SAFETY_STOPS = frozenset(
    {
        "marker_lost",
        "telemetry_stale",
        "telemetry_implausible",
        "link_lagging",
        "camera_stalled",
        "board_disarmed",
        "odometry_error",
        "path_moved",
        "left_area",  # an excitation run (--excite) whose point P left its radius
    }
)


class Phase(Enum):
    WAITING = "waiting"  # not armed yet
    ACQUIRING = "acquiring"  # armed and held still until the first pose arrives
    TRACKING = "tracking"
    ENDING = "ending"  # reference stopped at the path end, robot settling
    STOPPED = "stopped"


@dataclass(frozen=True)
class PoseMeasurement:
    """A pose measured at ``t_capture_s`` (marker detection or, in sim, the noisy truth)."""

    pose: Pose
    t_capture_s: float


@dataclass(frozen=True)
class TickRecord:
    """One row of the run log: one inner-loop (telemetry-rate) tick."""

    t_s: float
    phase: str
    x_m: float  # latest measured pose of P_o
    y_m: float
    heading_rad: float
    xp_m: float  # point P of that pose (eq. 15)
    yp_m: float
    xr_m: float  # reference point R now
    yr_m: float
    heading_r_rad: float
    s_m: float
    v_r_mps: float
    omega_r_radps: float
    e1_m: float  # errors of the last outer step (eq. 19)
    e2_m: float
    e3_rad: float
    v_p_mps: float  # command of the last outer step (eq. 23)
    omega_p_radps: float
    v_mps: float  # measured twist (eq. 18 inverted from wheel speeds)
    omega_radps: float
    wheel_r_radps: float
    wheel_l_radps: float
    u_v_mps2: float  # acceleration input (eq. 25)
    u_omega_radps2: float
    tau_r_nm: float  # torque sent (eq. 12, limited)
    tau_l_nm: float
    pose_age_s: float  # now − capture time of the pose behind the command
    true_x_m: float = NAN  # ground truth, when the source knows it (sim)
    true_y_m: float = NAN
    true_heading_rad: float = NAN


def telemetry_problem(
    tel: Telemetry,
    prev_board_t_s: float | None,
    max_wheel_radps: float,
    prev_received_t_s: float | None = None,
) -> str:
    """Why a wheel-speed sample cannot be believed, or "" when it can (DESIGN.md: telemetry
    is checked for plausibility before the loop believes it).

    Plausible: both wheel speeds finite and within ``max_wheel_radps``; the board's clock
    (unwrapped by the link) finite and, when ``prev_board_t_s`` is given (the last believed
    sample's), strictly after it, and, when that sample's host arrival time
    ``prev_received_t_s`` is given too, not ahead of the host's clock by more than
    MAX_BOARD_CLOCK_LEAD_S since it. A board that lies about any of these cannot be trusted
    about the rest either.
    """
    for side, w in (("right", tel.right_radps), ("left", tel.left_radps)):
        if not math.isfinite(w):
            return f"{side} wheel speed is {w}"
        if abs(w) > max_wheel_radps:
            return f"{side} wheel speed {w:.4g} rad/s exceeds {max_wheel_radps:.4g} rad/s"
    if not math.isfinite(tel.board_t_s):
        return f"board time is {tel.board_t_s}"
    if prev_board_t_s is not None and not tel.board_t_s > prev_board_t_s:
        back_s = prev_board_t_s - tel.board_t_s
        return (
            f"board time went back {back_s:.6f} s" if back_s > 0 else "board time did not advance"
        )
    if prev_board_t_s is not None and prev_received_t_s is not None:
        board_dt = tel.board_t_s - prev_board_t_s
        host_dt = tel.received_t_s - prev_received_t_s
        if board_dt - host_dt > MAX_BOARD_CLOCK_LEAD_S:
            return f"board time stepped {board_dt:.6g} s while the host's moved {host_dt:.6g} s"
    return ""


class TrackingLoop:
    """Owns the control state between ticks; the math it calls is pure."""

    def __init__(
        self,
        cfg: Config,
        path: ReferencePath,
        link: MotorLink,
        sink: Callable[[TickRecord], None] | None = None,
        truth: Callable[[], Pose | None] | None = None,
        excitation: Excitation | None = None,
        controller_gains: Any = None,
    ) -> None:
        self.cfg = cfg
        # the outer law: eq. 23 ("paper", "paper-exact") or a peer (control/controllers.py)
        # with its gains (data/controllers/NAME.toml unless given)
        self._controller = cfg.control.controller
        if self._controller in PEER_GAINS:
            self._peer_gains = controller_gains or peer_gains(self._controller)
        # --excite: no tracking; a hold law plus a multi-sine torque for `identify`, for
        # excitation.seconds from the first pose, stopped if P leaves excitation.radius_m
        self.excitation = excitation
        self._multisine = MultiSine.from_excitation(excitation) if excitation else None
        self._start_pose: Pose | None = None
        self.path = path
        # the heading lag e₃*(s) the offset point needs, once per path (control/heading_lag.py)
        self._lag = (
            heading_lag_profile(path, cfg.robot.point_offset_m)
            if cfg.control.uses_heading_lag
            else None
        )
        self.link = link
        self._sink = sink
        self._truth = truth
        self.phase = Phase.WAITING
        self.stop_reason: str | None = None
        self.stop_detail = ""  # what exactly, for a stop that needs explaining
        self._t0 = 0.0
        self._outer: OuterCommand = STOP_COMMAND
        self._pose: PoseMeasurement | None = None
        self._twist = Twist(0.0, 0.0)
        self._last_frame_t = 0.0  # both set by start(); checked only while running
        self._last_tel_t = 0.0
        self._end_t = 0.0
        # R comes to rest at a time known in advance (its motion depends on time only)
        self._ref_stop_s = time_to_stop(path.length_m, cfg.reference)
        self._seen_armed = False
        self._board_armed = True
        self._max_wheel_radps = wheel_speed_limit_radps(cfg)
        self._last_rx_t: float | None = None  # host time of the last sample looked at
        self._board_t_s: float | None = None  # board time of the last sample believed
        self._board_rx_t: float | None = None  # and when the host received it
        est = cfg.estimator
        self.latency_s = cfg.camera.latency_s or 0.0  # what the loop assumes (for timeouts)
        self._compensate = est.delay_compensation
        self._outer_each_tick = est.delay_compensation and est.outer_at_telemetry_rate
        # a gap in the odometry longer than the stale limit (plus a period) is a lost record
        max_gap_s = cfg.safety.telemetry_stale_s + 1.0 / cfg.rates.telemetry_hz
        horizon_s = max(
            est.odometry_horizon_s, 2.0 * (self.latency_s + cfg.safety.marker_timeout_s)
        )
        self._odometry = OdometryBuffer(horizon_s, max_gap_s)
        self._observer = TwistObserver(cfg.robot, est.wheel_speed_cutoff_hz)
        self._applied = Torques(0.0, 0.0)  # on the wheels since the last tick
        self._t_start = 0.0
        self._last_pose_arrival_t = 0.0

    # --- lifecycle -----------------------------------------------------------------------
    def start(self, t_s: float) -> None:
        """Arm the link at t_s; R starts moving when the first pose arrives."""
        self._t_start = self._t0 = t_s
        self._last_frame_t = t_s
        self._last_tel_t = t_s
        self._odometry.hold_still_before(t_s)  # a robot that was not armed did not move
        self.link.arm()
        self.phase = Phase.ACQUIRING

    def stop(self, reason: str, detail: str = "") -> None:
        """Zero torque and disarm; the first reason given is the one kept."""
        self.link.stop()
        if self.phase is not Phase.STOPPED:
            self.stop_reason = reason
            self.stop_detail = detail
        self.phase = Phase.STOPPED
        # keep the last errors in the log; only the command goes to zero
        self._outer = OuterCommand(self._outer.errors, Twist(0.0, 0.0), Twist(0.0, 0.0))

    @property
    def running(self) -> bool:
        return self.phase in (Phase.ACQUIRING, Phase.TRACKING, Phase.ENDING)

    @property
    def command(self) -> Twist:
        """The latest outer-loop command (v_p, ω_p); zero when stopped."""
        return self._outer.command

    def reference(self, t_s: float) -> ReferenceState:
        """R at t_s; at the start of the path until the run begins."""
        t_run = 0.0 if self.phase in (Phase.WAITING, Phase.ACQUIRING) else max(0.0, t_s - self._t0)
        ref = reference_at(self.path, self.cfg.reference, t_run)
        return ref if self._lag is None else with_heading_lag(ref, self._lag)

    # --- camera rate ---------------------------------------------------------------------
    def on_frame(self, meas: PoseMeasurement | None, t_s: float) -> None:
        """A camera frame was processed at t_s; ``meas`` is None when no marker was found."""
        self._last_frame_t = t_s
        if meas is None or not self.running:
            self.supervise(t_s)
            return
        self._pose = meas
        self._last_pose_arrival_t = t_s
        if self.phase is Phase.ACQUIRING:
            self.phase = Phase.TRACKING
            self._t0 = t_s  # the run begins: R starts moving now
            self._start_pose = meas.pose
        if not self._outer_each_tick:
            self._outer_step(t_s)
        self.supervise(t_s)

    def _outer_step(self, t_s: float) -> None:
        """Eq. 19/23 on the latest pose: carried to t_s by odometry, or as measured."""
        meas, c = self._pose, self.cfg
        if meas is None or self.phase not in (Phase.TRACKING, Phase.ENDING):
            return
        if self._compensate:
            try:
                pose = self._odometry.predict(meas.pose, meas.t_capture_s, t_s)
            except OdometryError as exc:
                self.stop("odometry_error", str(exc))
                return
            ref = self.reference(t_s)
        else:
            pose, ref = meas.pose, self.reference(meas.t_capture_s)
        if self._controller in PEER_GAINS:
            self._outer = self._peer_step(pose, ref)
        else:
            self._outer = outer_step(pose, ref, self._twist, c.gains, c.limits, c.robot)

    def _peer_step(self, pose: Pose, ref: ReferenceState) -> OuterCommand:
        """A peer law in eq. 23's place: the same pose, limits and inner loop."""
        c, g, name = self.cfg, self._peer_gains, self._controller
        if name == "kanayama":
            e, raw, rate = kanayama_law(pose, ref, self._twist, g)
            return limited(e, raw, rate, c.limits)
        v, a, s = c.reference.speed_mps, c.reference.decel_mps2, self._outer.progress_m
        if name == "rpp":
            p = rpp_law(pose, self.path, v, a, s, g)
        else:
            p = stanley_law(pose, self.path, v, a, s, c.robot.point_offset_m, g)
        return limited(p.errors, p.command, p.command_rate, c.limits, p.progress_m)

    # --- telemetry rate ------------------------------------------------------------------
    def on_telemetry(self, tel: Telemetry | None, t_s: float) -> Torques:
        """A wheel-speed sample (or its absence) at t_s: run eq. 25/12 and send the torque.

        An implausible sample is not believed (nothing of it reaches the state or the log)
        and stops the run: ``telemetry_implausible``.
        """
        if tel is not None:
            tel = self._plausible(tel)
        if tel is not None and self.running:
            self._check_command_lag(tel)
        if tel is not None and tel.received_t_s != self._last_tel_t:
            self._last_tel_t = tel.received_t_s
            self._seen_armed |= tel.armed
            self._board_armed = tel.armed
            measured = twist_from_wheel_speeds(
                WheelSpeeds(tel.right_radps, tel.left_radps), self.cfg.robot
            )
            # dated when the loop takes it (t_s), which the log records, so that a replay of
            # the log carries poses exactly as the run did; it trails the arrival by < 1 ms
            self._twist = self._observer.update(measured, t_s, self._applied)
            try:
                self._odometry.add(t_s, self._twist)
            except OdometryError as exc:
                self.stop("odometry_error", str(exc))
        self.supervise(t_s)
        if self.excitation is not None and self.running:
            u, tau = Twist(0.0, 0.0), self._excite_step(t_s)
            if self.running:
                self.link.send_torque(tau.right_nm, tau.left_nm)
            else:
                tau = Torques(0.0, 0.0)
            self._applied = tau
            self._log(t_s, u, tau, tel)
            return tau
        if self._outer_each_tick and self.running:
            self._outer_step(t_s)
        if self.phase is Phase.ACQUIRING:
            # armed, no pose yet: hold the robot still (v_p = 0) with the same inner law
            self._outer = STOP_COMMAND
        if self.running:
            u, tau = inner_step(
                self._outer, self._twist, self.cfg.gains, self.cfg.limits, self.cfg.robot
            )
            self.link.send_torque(tau.right_nm, tau.left_nm)
        else:
            u, tau = Twist(0.0, 0.0), Torques(0.0, 0.0)
        self._applied = tau
        self._log(t_s, u, tau, tel)
        return tau

    def _excite_step(self, t_s: float) -> Torques:
        """--excite: hold P near its start plus the multi-sine (control/excitation.py), on
        the latest pose carried to t_s; until the first pose, held still like a run."""
        c = self.cfg
        if self.phase is Phase.ACQUIRING or self._pose is None or self._start_pose is None:
            _, tau = inner_step(STOP_COMMAND, self._twist, c.gains, c.limits, c.robot)
            return tau
        meas = self._pose
        pose = meas.pose
        if self._compensate:
            try:
                pose = self._odometry.predict(meas.pose, meas.t_capture_s, t_s)
            except OdometryError as exc:
                self.stop("odometry_error", str(exc))
                return Torques(0.0, 0.0)
        hold = hold_torque(pose, self._start_pose, self._twist, c.robot)
        assert self._multisine is not None
        ex = excitation_torque(t_s - self._t0, self._multisine)
        return limit_torques(
            Torques(hold.right_nm + ex.right_nm, hold.left_nm + ex.left_nm), c.limits
        )

    def _plausible(self, tel: Telemetry) -> Telemetry | None:
        """``tel`` if it may be believed; else None, after stopping the run."""
        # the same sample may be handed in again (no newer one yet): its time is no step
        new = tel.received_t_s != self._last_rx_t
        self._last_rx_t = tel.received_t_s
        prev = self._board_t_s if new else None
        problem = telemetry_problem(tel, prev, self._max_wheel_radps, self._board_rx_t)
        if problem:
            if self.running:
                self.stop("telemetry_implausible", problem)
            return None
        self._board_t_s, self._board_rx_t = tel.board_t_s, tel.received_t_s
        return tel

    def _check_command_lag(self, tel: Telemetry) -> None:
        """Stop when the board is applying a command the host sent too long ago: a link (or a
        board) that delivers late, which the board's watchdog cannot see while late commands
        keep arriving. Measured by the host alone (the report's echo of the newest command
        against when it was sent), so the two clocks never meet.

        Only once the board echoes a command of this run (its ARM or later): before, the
        host sends a heartbeat every 0.1 s, and the newest command is naturally that old."""
        age, limit = tel.command_age_s, self.cfg.safety.command_lag_s
        ours = tel.command_sent_t_s >= self._t_start  # False for NaN
        if ours and math.isfinite(age) and age > limit:
            self.stop(
                "link_lagging",
                f"the board applied a command sent {age * 1e3:.0f} ms earlier "
                f"(limit {limit * 1e3:.0f} ms)",
            )

    # --- safety --------------------------------------------------------------------------
    def supervise(self, t_s: float) -> None:
        """Stop on stale inputs, lost marker or the end of the path (DESIGN.md, Safety)."""
        if not self.running:
            return
        s = self.cfg.safety
        camera = self._camera_problem(t_s)
        if camera is not None:
            self.stop(*camera)
        elif t_s - self._last_tel_t > s.telemetry_stale_s:
            heard = self._board_t_s is not None
            self.stop(
                "telemetry_stale",
                f"no telemetry for {(t_s - self._last_tel_t) * 1e3:.0f} ms"
                if heard
                else "no telemetry the loop could believe since arming",
            )
        elif self._seen_armed and not self._board_armed:
            # the board disarmed itself (watchdog, fault, reset): it will not re-arm on its
            # own, and tracking on as if it had would log commands no motor obeys
            self.stop("board_disarmed")
        elif self.excitation is not None:
            self._supervise_excitation(t_s)
        elif self.phase is Phase.TRACKING and self._tracking_done(t_s):
            self.phase = Phase.ENDING
            self._end_t = t_s
        elif self.phase is Phase.ENDING:
            still = (
                abs(self._twist.v_mps) < s.end_speed_mps
                and abs(self._twist.omega_radps) < END_TURN_RATE_RADPS
            )
            if still or t_s - self._end_t >= s.settle_at_end_s:
                self.stop("path_end")

    def _tracking_done(self, t_s: float) -> bool:
        """R has stopped at the path end; for a law that follows the path at its own pace
        (rpp, stanley), its closest point has reached the end (or twice R's time passed)."""
        if self._controller not in FOLLOWERS:
            return t_s - self._t0 >= self._ref_stop_s
        at_end = self._outer.progress_m >= self.path.length_m - FOLLOWER_END_M
        return at_end or t_s - self._t0 >= 2.0 * self._ref_stop_s

    def _supervise_excitation(self, t_s: float) -> None:
        """--excite ends after its time, or when P (as last measured) leaves the radius."""
        e = self.excitation
        if e is None or self.phase is not Phase.TRACKING or self._start_pose is None:
            return
        assert self._pose is not None
        away = distance_from_start_m(
            self._pose.pose, self._start_pose, self.cfg.robot.point_offset_m
        )
        if away > e.radius_m:
            self.stop("left_area", f"P is {away:.3f} m from its start (radius {e.radius_m} m)")
        elif t_s - self._t0 >= e.seconds:
            self.stop("duration")

    def _camera_problem(self, t_s: float) -> tuple[str, str] | None:
        """A stalled camera or a lost marker, as (reason, detail); None when all is well."""
        s = self.cfg.safety
        stall_s = s.camera_stall_periods / self.cfg.rates.camera_hz
        if self.phase is Phase.ACQUIRING:
            # the first frame needs its latency to arrive; then the usual limits apply
            waited = t_s - self._t_start - self.latency_s
            if self._last_frame_t == self._t_start and waited > stall_s:
                return "camera_stalled", "no frame since arming"
            if waited > s.marker_timeout_s:
                return "marker_lost", "no pose since arming"
            return None
        if t_s - self._last_pose_arrival_t > s.marker_timeout_s:
            return "marker_lost", ""
        # a pose that arrives on time but was taken long ago is as good as none: the arrival
        # clock alone let a camera delivering 1 s old frames steer the robot for a whole run
        if self._pose is not None:
            age = t_s - self._pose.t_capture_s
            if age > self.latency_s + s.marker_timeout_s:
                return "marker_lost", (
                    f"the newest pose was taken {age:.3f} s ago (assumed latency "
                    f"{self.latency_s:.3f} s + safety.marker_timeout_s {s.marker_timeout_s:g} s)"
                )
        if t_s - self._last_frame_t > stall_s:
            return "camera_stalled", ""
        return None

    # --- log -----------------------------------------------------------------------------
    def _log(self, t_s: float, u: Twist, tau: Torques, tel: Telemetry | None) -> None:
        if self._sink is None:
            return
        ref = self.reference(t_s)
        pose = self._pose.pose if self._pose is not None else Pose(NAN, NAN, NAN)
        xp, yp = tracking_point(pose, self.cfg.robot.point_offset_m)
        e, cmd = self._outer.errors, self._outer.command
        truth = self._truth() if self._truth is not None else None
        self._sink(
            TickRecord(
                t_s=t_s,
                phase=self.phase.value,
                x_m=pose.x_m,
                y_m=pose.y_m,
                heading_rad=pose.heading_rad,
                xp_m=xp,
                yp_m=yp,
                xr_m=ref.x_m,
                yr_m=ref.y_m,
                heading_r_rad=ref.heading_rad,
                s_m=ref.s_m,
                v_r_mps=ref.speed_mps,
                omega_r_radps=ref.omega_radps,
                e1_m=e.e1_m,
                e2_m=e.e2_m,
                e3_rad=e.e3_rad,
                v_p_mps=cmd.v_mps,
                omega_p_radps=cmd.omega_radps,
                v_mps=self._twist.v_mps,
                omega_radps=self._twist.omega_radps,
                wheel_r_radps=tel.right_radps if tel is not None else NAN,
                wheel_l_radps=tel.left_radps if tel is not None else NAN,
                u_v_mps2=u.v_mps,
                u_omega_radps2=u.omega_radps,
                tau_r_nm=tau.right_nm,
                tau_l_nm=tau.left_nm,
                pose_age_s=t_s - self._pose.t_capture_s if self._pose is not None else NAN,
                true_x_m=truth.x_m if truth is not None else NAN,
                true_y_m=truth.y_m if truth is not None else NAN,
                true_heading_rad=truth.heading_rad if truth is not None else NAN,
            )
        )
