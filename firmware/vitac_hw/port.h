/* What differs between the AVR build and the host unit-test build of the pure-C files:
 * only where constant tables live (flash on the AVR, ordinary memory on the host). */
#ifndef VITAC_PORT_H
#define VITAC_PORT_H

#ifdef __AVR__
#include <avr/pgmspace.h>
#define FLASH_TABLE PROGMEM
#define FLASH_WORD(addr) pgm_read_word(addr)
#else
#define FLASH_TABLE
#define FLASH_WORD(addr) (*(addr))
#endif

#endif
