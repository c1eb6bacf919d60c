"""``ProtocolSimLink``: the simulator's MotorLink, speaking the real STM32 protocol.

Host driver (LinkHost) → in-memory pipe → emulated board → RobotPlant, and telemetry back,
all on simulated time. Every `wmrtrack sim` run thereby exercises the codec, the board's
watchdog and limits and the host's staleness gate. Deterministic for a given seed (the seed
drives the telemetry noise; nothing reads the wall clock).
"""

from __future__ import annotations

from dataclasses import replace

from wmrtrack.drivers.link_host import HostConfig, HostLinkMixin, LinkHost
from wmrtrack.drivers.sim.byte_pipe import BytePipe
from wmrtrack.drivers.sim.emulated_board import BoardConfig, EmulatedBoard
from wmrtrack.drivers.sim.plant import RobotPlant

_MIN_STEP_S = 1e-9  # [s] shorter plant steps are rounding noise, not physics


class ProtocolSimLink(HostLinkMixin):
    """MotorLink on simulated time. Call ``advance(dt_s)`` between reads and sends.

    Bytes cross the pipe without delay: the host's writes reach the board at the start of
    the next ``advance`` and the board's frames reach the host at the simulated instant they
    are sent. Between board events (telemetry due, watchdog expiry) the plant integrates with
    the torque the board applies, in steps of at most its ``step_s``.
    """

    def __init__(
        self,
        plant: RobotPlant,
        board: BoardConfig | None = None,
        telemetry_rate_hz: float = 200.0,
        seed: int = 0,
        telemetry_noise_radps: float = 0.0,
        host: HostConfig | None = None,
    ) -> None:
        board = board or BoardConfig()
        if board.telemetry_rate_hz != telemetry_rate_hz:
            board = replace(board, telemetry_rate_hz=telemetry_rate_hz)
        self.plant = plant
        self.t_s = plant.t_s
        self.to_board = BytePipe()
        self.board = EmulatedBoard(
            plant, board, t_s=self.t_s, seed=seed, telemetry_noise_radps=telemetry_noise_radps
        )
        self.host = LinkHost(self.to_board.write, self._now, host)
        self.host.connect()

    def _now(self) -> float:
        return self.t_s

    def advance(self, dt_s: float) -> None:
        """Move simulated time forward by ``dt_s``, running board, plant and wire."""
        if dt_s < 0.0:
            raise ValueError(f"advance needs dt_s >= 0, got {dt_s!r}")
        t_end = self.t_s + dt_s
        board, host, plant = self.board, self.host, self.plant
        self._deliver()
        while True:
            t_next = min(board.next_deadline_s(), t_end)
            if t_next - self.t_s > _MIN_STEP_S:
                plant.advance(t_next - self.t_s)
            self.t_s = max(self.t_s, t_next)
            out = board.update(self.t_s)
            if out:
                host.feed(out)
            host.tick()
            self._deliver()
            if self.t_s >= t_end:
                break
        self.t_s = t_end

    def _deliver(self) -> None:
        if len(self.to_board):
            replies = self.board.receive(self.to_board.read(), self.t_s)
            if replies:
                self.host.feed(replies)

    # MotorLink: arm, clear_fault, send_torque, telemetry, stop, health from HostLinkMixin
