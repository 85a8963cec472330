/* CRC-16/XMODEM (poly 0x1021, init 0, no reflection): the protocol's checksum.
 * Table-driven so the main loop spends about a dozen cycles per byte on the AVR. */
#ifndef VITAC_CRC16_H
#define VITAC_CRC16_H

#include <stdint.h>
#include "port.h"

extern const uint16_t crc16_table[256] FLASH_TABLE;

static inline __attribute__((always_inline)) uint16_t crc16_update(uint16_t crc, uint8_t byte)
{
    return (uint16_t)(crc << 8) ^ FLASH_WORD(&crc16_table[(uint8_t)(crc >> 8) ^ byte]);
}

uint16_t crc16_block(uint16_t crc, const uint8_t *data, uint16_t len);

#endif
