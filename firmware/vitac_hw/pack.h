/* 10-bit sample packing of protocol v1: groups of four samples take five bytes, the four
 * low bytes as they come, then one byte of the four high pairs, s0 in bits 0-1 ... s3 in 6-7.
 * The high pairs are collected by shifting right two bits per sample, so the AVR needs no
 * variable shifts: after four samples the first pair has reached bits 0-1. */
#ifndef VITAC_PACK_H
#define VITAC_PACK_H

#include <stdint.h>

typedef struct {
    uint8_t hi;  /* high pairs of this group so far, newest in bits 6-7 */
    uint8_t n;   /* samples in this group so far */
} pack10_t;

static inline void pack10_init(pack10_t *p)
{
    p->hi = 0;
    p->n = 0;
}

/* Add one sample given as its low and high ADC bytes; returns 1 and sets *hi_byte when the
 * group is complete (the caller then emits lo, then *hi_byte), else 0 (the caller emits lo). */
static inline uint8_t pack10_add(pack10_t *p, uint8_t hi, uint8_t *hi_byte)
{
    p->hi = (uint8_t)((p->hi >> 2) | (uint8_t)(hi << 6));
    if (++p->n < 4)
        return 0;
    *hi_byte = p->hi;
    pack10_init(p);
    return 1;
}

/* The fifth byte of a whole group, from the four samples' high bytes (each 0..3). */
static inline uint8_t pack10_group_hi(uint8_t h0, uint8_t h1, uint8_t h2, uint8_t h3)
{
    return (uint8_t)(h0 | (h1 << 2) | (h2 << 4) | (h3 << 6));
}

/* Close a partial last group with zero samples (they are part of the CRC); returns bytes written (0..4). */
uint8_t pack10_finish(pack10_t *p, uint8_t out[4]);

/* Bytes that n samples take when packed. */
static inline uint16_t pack10_size(uint16_t n)
{
    return (uint16_t)(5 * ((n + 3) / 4));
}

#endif
