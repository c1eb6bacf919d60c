/* Shared by hw_sim.c and hw_board.c: SysTick and the RX ring (see hw_common.c). */
#ifndef WMR_HW_COMMON_H
#define WMR_HW_COMMON_H

#include "hw.h"

#define HW_RX_RING_SIZE 1024u /* [bytes] a power of two; > 10 ms of 921 600 baud */
#define HW_TX_TIMEOUT_LOOPS 20000u /* polls of TXE before a byte is given up */

/* SysTick from the processor clock, one interrupt per HW_TICK_US. */
void hw_systick_start(uint32_t core_hz);

/* From the RX interrupt: one received byte into the ring (counted and dropped if full). */
void hw_rx_push(uint8_t byte);

#endif /* WMR_HW_COMMON_H */
