/*
 * The firmware's main loop: received bytes go to the protocol core as they arrive, stamped
 * with the tick's board time; once a tick (1 ms of SysTick) the core's timers run, the
 * torque it decided is applied, and the hardware layer steps (encoders or simulation).
 * Interrupt handlers only move bytes and count ticks (hw_common.c).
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
    uint32_t done = hw_ticks(); /* the last tick whose work is done */
    for (;;) {
        uint32_t now_us = done * HW_TICK_US;
        uint8_t byte;
        while (hw_link_read(&byte)) {
            wmr_board_rx(&board, byte, now_us);
        }
        board.rx_lost = hw_link_rx_overruns();
        hw_set_torque(board.tau_right_nm, board.tau_left_nm);
        if (hw_ticks() == done) {
            hw_wait(done);
            continue;
        }
        done++; /* one tick at a time, so the robot's clock never skips a step */
        now_us = done * HW_TICK_US;
        float right_radps, left_radps;
        hw_wheel_speeds(&right_radps, &left_radps);
        wmr_board_update(&board, now_us, right_radps, left_radps);
        hw_set_torque(board.tau_right_nm, board.tau_left_nm);
        hw_step(now_us);
    }
}
