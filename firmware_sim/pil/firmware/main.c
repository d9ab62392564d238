/* main.c: the csched scheduler node as bare-metal firmware (processor in the loop).
 *
 * Waits for CAN frames and answers every valid STATE frame with an INDEX frame; the plant owns
 * the 10 ms schedule, so the node is driven by frame arrival, as a CAN receive interrupt would
 * drive it. The counters start afresh whenever the bus opens; the held index (held selection)
 * also at every EPISODE frame, one per episode. With NODE_TRACE (the PIL build
 * sets it) each handled frame prints one `csched-pil frame ...` console line: its result, its
 * cost in cycles and the node's counters so far, which the host turns into its report.
 *
 * Files: main.c (this loop), scheduler_node.c (the node's rules), e2e.c (CRC-8), policy.c
 * (the exported policy), csched_can.c (the frame codec generated from csched.dbc); the
 * board-specific part: can_port_slcan.c (CAN over a serial line) and board_mps2_an386.c.
 */
#include <stdio.h>

#include "board.h"
#include "can_port.h"
#include "csched_policy.h"
#include "scheduler_node.h"

#ifndef NODE_TRACE
#define NODE_TRACE 0
#endif

static scheduler_node_t node;

static void trace(const node_event_t *e)
{
    const uint32_t *r = node.results;
    printf("csched-pil frame result=%s counter=%u index=%ld tick=%lu step=%lu received=%lu "
           "answered=%lu malformed=%lu crc=%lu range=%lu repeated=%lu backend_errors=%lu "
           "send_errors=%lu port_errors=%lu\n",
           node_result_name(e->result), (unsigned)e->counter, (long)e->index,
           (unsigned long)e->tick_cycles, (unsigned long)e->step_cycles,
           (unsigned long)node.received, (unsigned long)r[NODE_ANSWERED],
           (unsigned long)r[NODE_MALFORMED], (unsigned long)r[NODE_CRC],
           (unsigned long)r[NODE_RANGE], (unsigned long)r[NODE_REPEATED],
           (unsigned long)r[NODE_BACKEND_ERROR], (unsigned long)r[NODE_SEND_ERROR],
           (unsigned long)can_port_errors());
}

int main(void)
{
    uint32_t cal_cycles, cal_ticks;
    board_init();
    can_port_init();
    scheduler_node_reset(&node);
    board_calibration(&cal_cycles, &cal_ticks);
    printf("csched-pil ready policy=%s clock_hz=%lu calibration=%lu/%lu\n",
           CSCHED_POLICY_SOURCE_SHA256, (unsigned long)BOARD_CLOCK_HZ, (unsigned long)cal_cycles,
           (unsigned long)cal_ticks);
    for (;;) {
        can_frame_t frame;
        if (can_port_receive(&frame) == CAN_PORT_BUS_ON) {
            scheduler_node_reset(&node);
            if (NODE_TRACE) printf("csched-pil open\n");
            continue;
        }
        const node_event_t event = scheduler_node_handle(&node, &frame);
        if (NODE_TRACE && event.result != NODE_IGNORED) trace(&event);
    }
}
