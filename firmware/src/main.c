/*
 * The firmware's main loop: received bytes go to the protocol core as they arrive and the
 * torque they carry is applied at once; once a tick (SysTick, HW_TICK_US) the hardware
 * layer steps (encoders, or the simulated robot), then the core's timers run (watchdog,
 * session, telemetry) and their torque is applied. Interrupt handlers only move bytes and
 * count ticks (hw_common.c).
 *
 * Board time is the tick count times HW_TICK_US. Bytes that arrive between ticks n-1 and n
 * are dated tick n: the time at which the board next reports, so the first TELEMETRY that
 * shows a frame carries exactly the frame's date, and the watchdog, counted from that date,
 * never ends before 100 ms after the frame's arrival (and at most one tick after).
 */
#include "hw.h"
#include "wmr_board.h"

static wmr_board_t board;

static void link_send(const uint8_t *wire, size_t len)
{
    hw_link_write(wire, len);
}

int main(void)
{
    hw_init();
    wmr_board_init(&board, link_send);
    /* a lone delimiter at start-up ends whatever half frame the host's decoder holds from
     * before the reset (docs/protocol.md, "Reset report"); under QEMU it also makes the
     * pty backend notice at once that the host side is open */
    static const uint8_t delimiter = 0x00;
    hw_link_write(&delimiter, 1);
    uint32_t done = hw_ticks(); /* the last tick whose work is done */
    for (;;) {
        uint32_t next_us = (done + 1u) * HW_TICK_US; /* the date of bytes arriving now */
        uint8_t byte;
        while (hw_link_read(&byte)) {
            wmr_board_rx(&board, byte, next_us);
        }
        board.rx_lost = hw_link_rx_overruns();
        hw_set_torque(board.tau_right_nm, board.tau_left_nm);
        if (hw_ticks() == done) {
            hw_wait(done);
            continue;
        }
        done++; /* one tick at a time, so the robot's clock never skips a step */
        hw_step(next_us);
        float right_radps, left_radps;
        hw_wheel_speeds(&right_radps, &left_radps);
        wmr_board_update(&board, next_us, right_radps, left_radps);
        hw_set_torque(board.tau_right_nm, board.tau_left_nm);
    }
}
