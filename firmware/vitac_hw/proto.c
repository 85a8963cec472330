#include <string.h>

#include "crc16.h"
#include "proto.h"

void parser_init(parser_t *p)
{
    p->n = 0;
}

void parser_push(parser_t *p, uint8_t byte)
{
    if (p->n == sizeof p->buf) {  /* cannot happen: a full window is always resolved by parser_next */
        memmove(p->buf, p->buf + 1, --p->n);
    }
    p->buf[p->n++] = byte;
}

static void drop(parser_t *p, uint8_t k)
{
    p->n -= k;
    memmove(p->buf, p->buf + k, p->n);
}

uint8_t parser_next(parser_t *p, command_t *out)
{
    for (;;) {
        if (p->n == 0)
            return 0;
        if (p->buf[0] != PROTO_SYNC0) {
            drop(p, 1);
            continue;
        }
        if (p->n < 2)
            return 0;
        if (p->buf[1] != PROTO_SYNC1) {
            drop(p, 1);
            continue;
        }
        if (p->n < PROTO_HEADER)
            return 0;
        uint16_t len = (uint16_t)(p->buf[4] | (p->buf[5] << 8));
        if (len > PROTO_MAX_CMD_PAYLOAD) {
            drop(p, 1);
            continue;
        }
        uint8_t total = (uint8_t)(PROTO_HEADER + len + PROTO_CRC);
        if (p->n < total)
            return 0;
        uint16_t crc = crc16_block(0, p->buf + 2, (uint16_t)(PROTO_HEADER - 2 + len));
        uint16_t got = (uint16_t)(p->buf[total - 2] | (p->buf[total - 1] << 8));
        if (crc != got) {
            out->type = 0;
            out->error = ERR_BAD_CRC;
            out->len = 0;
            drop(p, 1);
            return 1;
        }
        uint8_t version = p->buf[2];
        out->type = p->buf[3];
        out->len = (uint8_t)len;
        memcpy(out->payload, p->buf + PROTO_HEADER, len);
        drop(p, total);
        proto_validate(out, version);
        return 1;
    }
}

void proto_validate(command_t *cmd, uint8_t version)
{
    int8_t expect;
    cmd->error = 0;
    if (version != PROTO_VERSION) {
        cmd->error = ERR_BAD_VERSION;
        return;
    }
    switch (cmd->type) {
    case CMD_START:
    case CMD_STOP:
    case CMD_INFO:
        expect = 0;
        break;
    case CMD_SET_MODE:
        expect = 5;
        break;
    case CMD_SET_IDENTITY:
        expect = 22;
        break;
    default:
        cmd->error = ERR_UNKNOWN_TYPE;
        return;
    }
    if (cmd->len != expect) {
        cmd->error = ERR_BAD_LENGTH;
        return;
    }
    if (cmd->type == CMD_SET_MODE && cmd->payload[0] > 1)
        cmd->error = ERR_BAD_VALUE;
    if (cmd->type == CMD_SET_IDENTITY) {
        uint8_t rows = cmd->payload[20], cols = cmd->payload[21];
        if (rows < 1 || rows > 16 || cols < 1 || cols > 16)
            cmd->error = ERR_BAD_VALUE;
        for (uint8_t i = 4; i < 20; i++)
            if (cmd->payload[i] > 0x7E)
                cmd->error = ERR_BAD_VALUE;
    }
}

static uint8_t *put_u32(uint8_t *o, uint32_t v)
{
    for (uint8_t i = 0; i < 4; i++, v >>= 8)
        *o++ = (uint8_t)v;
    return o;
}

void proto_info_payload(const info_t *info, uint8_t out[INFO_PAYLOAD])
{
    uint8_t *o = out;
    *o++ = info->fw[0];
    *o++ = info->fw[1];
    *o++ = info->fw[2];
    *o++ = PROTO_VERSION;
    o = put_u32(o, info->serial);
    memcpy(o, info->pad_id, PAD_ID_SIZE);
    o += PAD_ID_SIZE;
    *o++ = info->rows;
    *o++ = info->cols;
    *o++ = info->bits;
    *o++ = info->mode;
    o = put_u32(o, info->period_us);
    o = put_u32(o, info->baud);
    *o = info->streaming;
}

uint8_t proto_envelope(uint8_t type, const uint8_t *payload, uint8_t len, uint8_t *out)
{
    out[0] = PROTO_SYNC0;
    out[1] = PROTO_SYNC1;
    out[2] = PROTO_VERSION;
    out[3] = type;
    out[4] = len;
    out[5] = 0;
    memcpy(out + PROTO_HEADER, payload, len);
    uint16_t crc = crc16_block(0, out + 2, (uint16_t)(PROTO_HEADER - 2 + len));
    out[PROTO_HEADER + len] = (uint8_t)crc;
    out[PROTO_HEADER + len + 1] = (uint8_t)(crc >> 8);
    return (uint8_t)(PROTO_HEADER + len + PROTO_CRC);
}

void proto_frame_header(uint8_t out[FRAME_HEADER_BYTES], uint16_t seq, uint32_t board_us,
                        uint8_t rows, uint8_t cols, uint8_t flags, uint16_t packed_bytes)
{
    uint16_t len = (uint16_t)(FRAME_HEADER_BYTES - PROTO_HEADER + packed_bytes);
    out[0] = PROTO_SYNC0;
    out[1] = PROTO_SYNC1;
    out[2] = PROTO_VERSION;
    out[3] = MSG_FRAME;
    out[4] = (uint8_t)len;
    out[5] = (uint8_t)(len >> 8);
    out[6] = (uint8_t)seq;
    out[7] = (uint8_t)(seq >> 8);
    put_u32(out + 8, board_us);
    out[12] = rows;
    out[13] = cols;
    out[14] = 10;
    out[15] = flags;
}
