"""The two hardware interfaces of DESIGN.md: where frames come from, where torques go.

Real devices (camera, serial STM32 link) and their stand-ins (synthetic renderer, video
file, emulated board) implement these; the application loop sees nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class Frame:
    """One camera image with its capture time [s] and running index.

    ``t_s`` is the exposure time on the loop's clock (DESIGN.md: a pose is dated at the
    exposure, never at arrival); ``t_grab_s`` when the program got the frame (NaN when the
    source does not say). ``truth`` carries the renderer's exact ground truth for synthetic
    frames (None for real).
    """

    image: np.ndarray
    t_s: float
    index: int
    truth: Any = field(default=None, compare=False)
    t_grab_s: float = math.nan


class FrameSource(Protocol):
    """Anything that yields frames: camera, video file, synthetic renderer."""

    def read(self) -> Frame | None:
        """The next frame, or None when the source is exhausted or has failed."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class Telemetry:
    """One wheel-speed report from the motor board.

    ``board_t_s`` is the board's own clock; ``received_t_s`` the host's clock when the
    report arrived (the one to judge staleness against).
    """

    board_t_s: float
    received_t_s: float
    right_radps: float
    left_radps: float
    armed: bool
    faults: int = 0
    last_command_seq: int = 0
    rx_errors: int = 0
    # [s] host clock: how long before this report arrived the host sent the newest command
    # the board had processed, and when it sent it (NaN: unknown, e.g. nothing sent yet, or
    # a replay)
    command_age_s: float = math.nan
    command_sent_t_s: float = math.nan


class MotorLink(Protocol):
    """Wheel-torque actuator with wheel-speed feedback (the STM32 board or a stand-in)."""

    def arm(self) -> None:
        """Allow torque. Real boards need CLEAR_FAULT first after a fault."""
        ...

    def send_torque(self, tau_r_nm: float, tau_l_nm: float) -> None:
        """Command wheel torques [N·m]; ignored by the board unless armed."""
        ...

    def telemetry(self) -> Telemetry | None:
        """The latest wheel-speed report, or None if none has arrived yet."""
        ...

    def stop(self) -> None:
        """Zero torque and disarm. Must be safe to call at any time, repeatedly."""
        ...
