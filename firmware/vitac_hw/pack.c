#include "pack.h"

uint8_t pack10_finish(pack10_t *p, uint8_t out[4])
{
    uint8_t n = 0;
    if (p->n == 0)
        return 0;
    while (!pack10_add(p, 0, &out[n + 1]))
        out[n++] = 0;
    out[n] = 0;
    return (uint8_t)(n + 2);
}
