/* Scan order of the pad: row-major, driven line r (74HC595 output r) outer, mux channel c inner.
 *
 * The shift-register chain holds a walking one: moving to the next line is one clock with
 * data 0, and wrapping to line 0 clocks a 1 in while pushing the old 1 out of the chain's
 * end (QH' of the last register), so exactly one line is ever latched high. */
#ifndef VITAC_SCAN_H
#define VITAC_SCAN_H

#include <stdint.h>

#define SCAN_CHAIN_BITS 16  /* two daisy-chained 74HC595 */

/* Step (r, c) to the next unit of a rows x cols scan. Returns the number of shift clocks that
 * moves the chain's one from line r to the new line (0: same line); the last of those clocks
 * carries data 1 exactly when the new line is 0. */
static inline uint8_t scan_next(uint8_t *r, uint8_t *c, uint8_t rows, uint8_t cols)
{
    if (++*c < cols)
        return 0;
    *c = 0;
    if (++*r < rows)
        return 1;
    *r = 0;
    return (uint8_t)(SCAN_CHAIN_BITS - (rows - 1));
}

/* Clocks that put the chain's one on line 0 from any state (all 16 bits flushed). */
#define SCAN_RESET_SHIFTS SCAN_CHAIN_BITS

#endif
