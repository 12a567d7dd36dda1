/* The MAVLink 2 wire path of the messages of every control period (interfaces/wire.py).
 *
 * What the MAVLink 2 serialisation spec (mavlink.io/en/guide/serialization.html) and the
 * signing spec (mavlink.io/en/guide/message_signing.html) define, and pymavlink's
 * MAVLink_message._pack / MAVLink.parse_char / check_signature do in Python:
 *
 *   frame     = header (10 B) + payload (trailing zero bytes removed, at least one kept)
 *               + CRC-16/MCRF4XX (2 B, little endian) [+ signature (13 B)]
 *   header    = 0xFD, payload length, incompat flags (1 = signed), compat flags, sequence,
 *               system id, component id, message id (24 bit, little endian)
 *   CRC       = MCRF4XX over header[1:] + payload, then the message's CRC_EXTRA byte
 *   signature = link id (1 B), timestamp (48 bit, 10 us units since 2015-01-01, little endian),
 *               the first 6 bytes of SHA-256(secret key (32 B) + header + payload + CRC + link id
 *               + timestamp)
 *
 * Nothing here knows a message: the table of (message id, CRC_EXTRA) comes from the
 * generated dialect's classes at import (wire.py), and the payload bytes from each class's own
 * struct. SHA-256 is FIPS 180-4 (tested against hashlib, tests/test_wire.py).
 */
#include <stdint.h>
#include <string.h>

#define WIRE_MAGIC_V2 0xFD
#define WIRE_HEADER_LEN 10
#define WIRE_SIGNATURE_LEN 13
#define WIRE_IFLAG_SIGNED 0x01
#define WIRE_MAX_MESSAGES 32
#define WIRE_KEY_LEN 32

/* ------------------------------------------------------------------ CRC-16/MCRF4XX (X.25) */
static uint16_t crc_accumulate(uint8_t b, uint16_t crc)
{
    uint8_t tmp = b ^ (uint8_t)(crc & 0xFF);
    tmp ^= (uint8_t)(tmp << 4);
    return (uint16_t)((crc >> 8) ^ ((uint16_t)tmp << 8) ^ ((uint16_t)tmp << 3) ^ (tmp >> 4));
}

/* CRC of n bytes from crc (0xFFFF to start). */
uint16_t mrs_wire_crc(const uint8_t *buf, long n, uint16_t crc)
{
    for (long i = 0; i < n; i++)
        crc = crc_accumulate(buf[i], crc);
    return crc;
}

/* ------------------------------------------------------------------ SHA-256 (FIPS 180-4) */
static const uint32_t SHA_K[64] = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
    0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
    0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
    0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
    0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
    0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
    0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};

#define ROTR(x, n) (((x) >> (n)) | ((x) << (32 - (n))))

static void sha256_block(uint32_t h[8], const uint8_t *p)
{
    uint32_t w[64], a, b, c, d, e, f, g, k;
    for (int i = 0; i < 16; i++)
        w[i] = (uint32_t)p[4 * i] << 24 | (uint32_t)p[4 * i + 1] << 16 | (uint32_t)p[4 * i + 2] << 8 | p[4 * i + 3];
    for (int i = 16; i < 64; i++) {
        uint32_t s0 = ROTR(w[i - 15], 7) ^ ROTR(w[i - 15], 18) ^ (w[i - 15] >> 3);
        uint32_t s1 = ROTR(w[i - 2], 17) ^ ROTR(w[i - 2], 19) ^ (w[i - 2] >> 10);
        w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    a = h[0]; b = h[1]; c = h[2]; d = h[3]; e = h[4]; f = h[5]; g = h[6]; k = h[7];
    for (int i = 0; i < 64; i++) {
        uint32_t t1 = k + (ROTR(e, 6) ^ ROTR(e, 11) ^ ROTR(e, 25)) + ((e & f) ^ (~e & g)) + SHA_K[i] + w[i];
        uint32_t t2 = (ROTR(a, 2) ^ ROTR(a, 13) ^ ROTR(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
        k = g; g = f; f = e; e = d + t1; d = c; c = b; b = a; a = t1 + t2;
    }
    h[0] += a; h[1] += b; h[2] += c; h[3] += d; h[4] += e; h[5] += f; h[6] += g; h[7] += k;
}

/* SHA-256 of the concatenation a (na bytes) + b (nb bytes) into out[32]. */
static void sha256_two(const uint8_t *a, long na, const uint8_t *b, long nb, uint8_t out[32])
{
    uint32_t h[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    uint8_t block[64];
    long fill = 0, total = na + nb;
    for (long i = 0; i < total; i++) {
        block[fill++] = i < na ? a[i] : b[i - na];
        if (fill == 64) {
            sha256_block(h, block);
            fill = 0;
        }
    }
    block[fill++] = 0x80;
    if (fill > 56) {
        memset(block + fill, 0, (size_t)(64 - fill));
        sha256_block(h, block);
        fill = 0;
    }
    memset(block + fill, 0, (size_t)(56 - fill));
    uint64_t bits = (uint64_t)total * 8u;
    for (int i = 0; i < 8; i++)
        block[56 + i] = (uint8_t)(bits >> (56 - 8 * i));
    sha256_block(h, block);
    for (int i = 0; i < 8; i++) {
        out[4 * i] = (uint8_t)(h[i] >> 24);
        out[4 * i + 1] = (uint8_t)(h[i] >> 16);
        out[4 * i + 2] = (uint8_t)(h[i] >> 8);
        out[4 * i + 3] = (uint8_t)h[i];
    }
}

/* SHA-256 of n bytes (the test against hashlib). */
void mrs_wire_sha256(const uint8_t *data, long n, uint8_t out[32])
{
    sha256_two(data, n, data, 0, out);
}

/* The 6-byte signature of a frame whose first n bytes (through the timestamp) are given. */
static void signature(const uint8_t key[WIRE_KEY_LEN], const uint8_t *frame, long n, uint8_t sig[6])
{
    uint8_t digest[32];
    sha256_two(key, WIRE_KEY_LEN, frame, n, digest);
    memcpy(sig, digest, 6);
}

/* ------------------------------------------------------------------ the link's context */
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "wire.c copies doubles and integers as little-endian bytes (the MAVLink wire order)"
#endif
#define WIRE_MAX_FIELDS 16
enum { T_DOUBLE, T_FLOAT, T_UINT32, T_UINT16, T_UINT8, T_INT32, T_INT16, T_INT8 };

/* One field of a message: its type, element count (1 for a scalar), byte offset in the payload
 * (wire order: sorted by type size) and position in the message's values (the class's
 * fieldnames order, arrays flattened). */
typedef struct {
    int32_t type, count, wire_off, value_off;
} WireField;

/* The messages a link frames and scans (wire.py fills the table from the dialect's classes:
 * ids, CRC_EXTRA bytes, field layouts) and its signing: key and link id (signing = 0: unsigned
 * frames only). */
typedef struct {
    int n;
    uint32_t msg_id[WIRE_MAX_MESSAGES];
    uint8_t crc_extra[WIRE_MAX_MESSAGES];
    int32_t size[WIRE_MAX_MESSAGES];       /* full payload size */
    int32_t n_values[WIRE_MAX_MESSAGES];
    int32_t n_fields[WIRE_MAX_MESSAGES];
    WireField field[WIRE_MAX_MESSAGES][WIRE_MAX_FIELDS];
    int signing;
    int link_id;
    uint8_t key[WIRE_KEY_LEN];
} WireContext;

/* One frame found by mrs_wire_scan (layout mirrored by wire.py's FRAME struct). */
typedef struct {
    int32_t start, end;        /* the frame's bytes in the datagram */
    int32_t index;             /* into the table */
    int32_t len;               /* payload length on the wire */
    uint8_t iflags, cflags, seq, sysid;
    uint8_t compid, sig_ok, link_id, pad;
    uint16_t crc, pad2;
    int32_t value_off;         /* where its values start in the scan's value buffer (-1: none) */
    uint64_t timestamp;        /* signing timestamp (signed frames) */
} WireFrame;

/* ------------------------------------------------------------------ payloads from and to values */
/* An integer field's value: -1 unless v is an integer in [lo, hi] (NaN fails every comparison). */
static int int_in(double v, double lo, double hi, int64_t *out)
{
    if (!(v >= lo && v <= hi) || v != (double)(int64_t)v)
        return -1;
    *out = (int64_t)v;
    return 0;
}

/* The full payload of message ``index`` from its values; -1 if an integer field's value is not an
 * integer in its type's range (the codec's checks then say which). A double goes to a float
 * field by the C conversion (IEEE rounding; beyond the float range +-inf), as numpy's
 * astype(float32) that the codec uses. */
static int pack_payload(const WireContext *c, int index, const double *values, uint8_t *payload)
{
    static const double LO[] = {0, 0, 0, 0, 0, -2147483648.0, -32768.0, -128.0};
    static const double HI[] = {0, 0, 4294967295.0, 65535.0, 255.0, 2147483647.0, 32767.0, 127.0};
    static const int SIZE[] = {8, 4, 4, 2, 1, 4, 2, 1};
    for (int f = 0; f < c->n_fields[index]; f++) {
        const WireField *w = &c->field[index][f];
        uint8_t *p = payload + w->wire_off;
        const double *v = values + w->value_off;
        for (int i = 0; i < w->count; i++, p += SIZE[w->type]) {
            if (w->type == T_DOUBLE) {
                memcpy(p, &v[i], 8);
            } else if (w->type == T_FLOAT) {
                float x = (float)v[i];
                memcpy(p, &x, 4);
            } else {
                int64_t k;
                if (int_in(v[i], LO[w->type], HI[w->type], &k))
                    return -1;
                uint32_t u = (uint32_t)k;       /* two's complement: the low bytes are the wire bytes */
                memcpy(p, &u, (size_t)SIZE[w->type]);
            }
        }
    }
    return 0;
}

/* The values of message ``index`` from ``len`` payload bytes (zero-padded to its full size, as
 * the receiver of a truncated payload does). */
static void unpack_payload(const WireContext *c, int index, const uint8_t *wire, int len, double *values)
{
    uint8_t payload[256];
    int size = c->size[index];
    memset(payload, 0, sizeof payload);
    memcpy(payload, wire, (size_t)(len < size ? len : size));
    for (int f = 0; f < c->n_fields[index]; f++) {
        const WireField *w = &c->field[index][f];
        const uint8_t *p = payload + w->wire_off;
        double *v = values + w->value_off;
        for (int i = 0; i < w->count; i++) {
            switch (w->type) {
            case T_DOUBLE: memcpy(&v[i], p, 8); p += 8; break;
            case T_FLOAT: { float x; memcpy(&x, p, 4); v[i] = x; p += 4; break; }
            case T_UINT32: { uint32_t x; memcpy(&x, p, 4); v[i] = x; p += 4; break; }
            case T_UINT16: { uint16_t x; memcpy(&x, p, 2); v[i] = x; p += 2; break; }
            case T_UINT8: v[i] = *p; p += 1; break;
            case T_INT32: { int32_t x; memcpy(&x, p, 4); v[i] = x; p += 4; break; }
            case T_INT16: { int16_t x; memcpy(&x, p, 2); v[i] = x; p += 2; break; }
            default: v[i] = (int8_t)*p; p += 1; break;
            }
        }
    }
}

/* ------------------------------------------------------------------ framing */
/* Frame message ``index`` of the table into out (room for 10 + plen + 2 + 13 bytes); returns the
 * frame length. payload: the full payload (plen bytes, the class's struct); trailing zeros are
 * removed here. seq_sys_comp: sequence << 16 | system id << 8 | component id. Signed when the
 * context signs, with the 48-bit timestamp ts_hi << 24 | ts_lo. (Every argument is a C int or a
 * pointer: wire.py calls this without ctypes argtypes, ~1 us less per call.) */
int mrs_wire_frame(const WireContext *c, int index, const uint8_t *payload, int plen, int seq_sys_comp,
                   int ts_lo, int ts_hi, uint8_t *out)
{
    int len = plen;
    uint32_t msg_id = c->msg_id[index];
    while (len > 1 && payload[len - 1] == 0)
        len--;
    out[0] = WIRE_MAGIC_V2;
    out[1] = (uint8_t)len;
    out[2] = c->signing ? WIRE_IFLAG_SIGNED : 0;
    out[3] = 0;
    out[4] = (uint8_t)(seq_sys_comp >> 16);   /* sequence */
    out[5] = (uint8_t)(seq_sys_comp >> 8);    /* system id */
    out[6] = (uint8_t)seq_sys_comp;           /* component id */
    out[7] = (uint8_t)msg_id;
    out[8] = (uint8_t)(msg_id >> 8);
    out[9] = (uint8_t)(msg_id >> 16);
    memcpy(out + WIRE_HEADER_LEN, payload, (size_t)len);
    int n = WIRE_HEADER_LEN + len;
    uint16_t crc = crc_accumulate(c->crc_extra[index], mrs_wire_crc(out + 1, n - 1, 0xFFFF));
    out[n++] = (uint8_t)crc;
    out[n++] = (uint8_t)(crc >> 8);
    if (c->signing) {
        uint64_t timestamp = (uint64_t)(uint32_t)ts_hi << 24 | (uint32_t)ts_lo;
        out[n++] = (uint8_t)c->link_id;
        for (int i = 0; i < 6; i++)
            out[n++] = (uint8_t)(timestamp >> (8 * i));
        signature(c->key, out, n, out + n);
        n += 6;
    }
    return n;
}

/* Frame message ``index`` from its values (``n_values`` doubles from values + offset, the class's
 * fieldnames order); as mrs_wire_frame otherwise. -1 if a value does not fit its integer field. */
int mrs_wire_pack(const WireContext *c, int index, const double *values, int offset, int seq_sys_comp, int ts_lo,
                  int ts_hi, uint8_t *out)
{
    uint8_t payload[256];
    memset(payload, 0, sizeof payload);
    if (pack_payload(c, index, values + offset, payload))
        return -1;
    return mrs_wire_frame(c, index, payload, c->size[index], seq_sys_comp, ts_lo, ts_hi, out);
}

/* ------------------------------------------------------------------ scanning a datagram */
long mrs_wire_sizeof_frame(void) { return (long)sizeof(WireFrame); }
long mrs_wire_sizeof_context(void) { return (long)sizeof(WireContext); }

static int table_index(const WireContext *t, uint32_t id)
{
    for (int i = 0; i < t->n; i++)
        if (t->msg_id[i] == id)
            return i;
    return -1;
}

/* The frames of a datagram made only of complete MAVLink 2 frames of the table's messages with a
 * valid CRC, signed exactly when the context signs: their count (at most max), with sig_ok = 1
 * where the signature verifies and, when ``values`` is given, each frame's values unpacked into it
 * (at value_off; -1 once max_values would be exceeded). -1 for anything else (the generic parser then takes the whole
 * datagram and counts what is wrong with it). Reads only. (C ints and pointers, as frame.) */
int mrs_wire_scan(const WireContext *t, const uint8_t *data, int n, WireFrame *out, int max, double *values,
                  int max_values)
{
    long pos = 0;
    int count = 0, used = 0;
    const uint8_t *key = t->signing ? t->key : NULL;
    const long sig_len = key ? WIRE_SIGNATURE_LEN : 0;
    const uint8_t want_iflags = key ? WIRE_IFLAG_SIGNED : 0;
    if (n <= 0)
        return -1;   /* no frame at all: the link counts it as empty */
    while (pos < n) {
        if (count >= max || n - pos < 12)
            return -1;
        const uint8_t *h = data + pos;
        if (h[0] != WIRE_MAGIC_V2 || h[2] != want_iflags)
            return -1;
        long crc_at = pos + WIRE_HEADER_LEN + h[1];
        long end = crc_at + 2 + sig_len;
        if (end > n)
            return -1;
        int idx = table_index(t, (uint32_t)h[7] | (uint32_t)h[8] << 8 | (uint32_t)h[9] << 16);
        if (idx < 0)
            return -1;
        uint16_t crc = (uint16_t)(data[crc_at] | data[crc_at + 1] << 8);
        if (crc_accumulate(t->crc_extra[idx], mrs_wire_crc(h + 1, crc_at - pos - 1, 0xFFFF)) != crc)
            return -1;
        WireFrame *f = out + count++;
        memset(f, 0, sizeof *f);
        f->start = (int32_t)pos;
        f->end = (int32_t)end;
        f->index = idx;
        f->len = h[1];
        f->iflags = h[2];
        f->cflags = h[3];
        f->seq = h[4];
        f->sysid = h[5];
        f->compid = h[6];
        f->crc = crc;
        f->value_off = -1;
        if (values && used + t->n_values[idx] <= max_values) {
            f->value_off = used;
            unpack_payload(t, idx, h + WIRE_HEADER_LEN, h[1], values + used);
            used += t->n_values[idx];
        }
        if (key) {
            uint8_t sig[6];
            const uint8_t *s = data + crc_at + 2;
            f->link_id = s[0];
            for (int i = 0; i < 6; i++)
                f->timestamp |= (uint64_t)s[1 + i] << (8 * i);
            signature(key, h, crc_at + 2 + 7 - pos, sig);
            uint8_t diff = 0;   /* constant time, as hmac.compare_digest */
            for (int i = 0; i < 6; i++)
                diff |= (uint8_t)(sig[i] ^ s[7 + i]);
            f->sig_ok = diff == 0;
        }
        pos = end;
    }
    return count;
}
