/*
 * What both hardware builds share: the SysTick tick counter and the link's RX ring buffer.
 *
 * Hand-over between interrupts and the main loop: the SysTick handler only increments
 * `ticks`; the USART RX handler only writes ring[head] and then advances `rx_head` (or
 * counts an overrun when the ring is full). The main loop only reads ring[tail] and then
 * advances `rx_tail`. Each index has one writer and is a volatile 32-bit word (atomic on the
 * M4), so no lock is needed.
 */
#include "hw_common.h"

#include "stm32f4_regs.h"

static volatile uint32_t ticks;
static volatile uint8_t rx_ring[HW_RX_RING_SIZE];
static volatile uint32_t rx_head; /* written by the RX interrupt only */
static volatile uint32_t rx_tail; /* written by the main loop only */
static volatile uint32_t rx_overruns;

void SysTick_Handler(void)
{
    ticks++;
}

void hw_systick_start(uint32_t core_hz)
{
    SYST_RVR = core_hz / (1000000u / HW_TICK_US) - 1u;
    SYST_CVR = 0u;
    SYST_CSR = SYST_CSR_CLKSOURCE | SYST_CSR_TICKINT | SYST_CSR_ENABLE;
}

uint32_t hw_ticks(void)
{
    return ticks;
}

void hw_wait(uint32_t last_tick)
{
    /* with interrupts masked, a tick or byte that arrives between the test and the WFI
     * still wakes it (it is pending); the handler runs at the cpsie */
    __asm volatile("cpsid i" ::: "memory");
    if (ticks == last_tick && rx_head == rx_tail) {
        __asm volatile("wfi" ::: "memory");
    }
    __asm volatile("cpsie i" ::: "memory");
}

void hw_rx_push(uint8_t byte)
{
    uint32_t head = rx_head;
    if (head - rx_tail >= HW_RX_RING_SIZE) {
        rx_overruns++;
        return;
    }
    rx_ring[head % HW_RX_RING_SIZE] = byte;
    rx_head = head + 1u;
}

bool hw_link_read(uint8_t *byte)
{
    uint32_t tail = rx_tail;
    if (tail == rx_head) {
        return false;
    }
    *byte = rx_ring[tail % HW_RX_RING_SIZE];
    rx_tail = tail + 1u;
    return true;
}

uint32_t hw_link_rx_overruns(void)
{
    return rx_overruns;
}
