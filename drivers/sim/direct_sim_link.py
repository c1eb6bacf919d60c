"""A MotorLink straight onto the simulated robot, with no protocol in between.

For the vision-free and unit-level simulations; `wmrtrack sim` with the STM32 protocol uses
drivers.sim_link.ProtocolSimLink instead, which has the same shape (``advance``, ``plant``).
"""

from __future__ import annotations

import numpy as np

from wmrtrack.control.types import Torques
from wmrtrack.drivers.interfaces import Telemetry
from wmrtrack.drivers.sim.encoders import EncoderReadout
from wmrtrack.drivers.sim.plant import RobotPlant


class DirectSimLink:
    """Torques go to the plant the moment they are sent; telemetry is the plant's wheel speeds."""

    def __init__(
        self,
        plant: RobotPlant,
        seed: int = 0,
        telemetry_noise_radps: float = 0.0,
        encoder_counts_per_rev: int = 0,
    ) -> None:
        self.plant = plant
        # as a board reports them: counts per period (the first call measures nothing yet)
        self._encoders = EncoderReadout(encoder_counts_per_rev) if encoder_counts_per_rev else None
        self.armed = False
        self._rng = np.random.default_rng(seed)
        self._noise = telemetry_noise_radps
        self._seq = 0

    def arm(self) -> None:
        self.armed = True

    def send_torque(self, tau_r_nm: float, tau_l_nm: float) -> None:
        self._seq += 1
        if self.armed:
            self.plant.apply_torque(Torques(tau_r_nm, tau_l_nm))

    def telemetry(self) -> Telemetry | None:
        if self._encoders is not None:
            w = self._encoders.read(self.plant.wheel_angles_rad, self.plant.t_s)
        else:
            w = self.plant.wheel_speeds
        nr, nl = self._rng.normal(0.0, self._noise, 2) if self._noise > 0 else (0.0, 0.0)
        return Telemetry(
            board_t_s=self.plant.t_s,
            received_t_s=self.plant.t_s,
            right_radps=w.right_radps + float(nr),
            left_radps=w.left_radps + float(nl),
            armed=self.armed,
            last_command_seq=self._seq,
        )

    def stop(self) -> None:
        self.armed = False
        self.plant.apply_torque(Torques(0.0, 0.0))

    def advance(self, dt_s: float) -> None:
        self.plant.advance(dt_s)
