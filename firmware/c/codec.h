/* Allocation-free pack/unpack of SoftArm frames with shifts and masks only: the C99 twin of
 * firmware/codec.py (FrameCodec, TxFrame and the float32 helpers; the layout rules are in
 * its docstring and in firmware/frames.py).
 *
 * A struct frame_codec holds the flattened signal tables of one frame layout (FrameCodec's
 * fields, same names; Python's `signed` is `is_signed` here; the frame's name and CAN ID are
 * left out: frames of one layout share one codec, ModuleTip_01 .. ModuleTip_64 and
 * FormationRef_i among them; encode and pack take the frame's CAN ID, the E2E data ID). It is const data:
 * on an MCU a generator writes its initialiser from the Python objects (firmware/frames.py)
 * into flash; in the simulator hil_sim/cimage.py fills one with ffi.new. 124 bytes (8
 * signals of 7 one-byte fields and 2 int32 limits, 2 bytes of sizes). Every function only
 * reads its codec, so one codec serves any number of tasks at once (reentrant, no globals).
 * A struct tx_frame is the RAM of one transmitted frame (its buffer and alive counter; 28
 * bytes on a 32-bit MCU) and points to its const codec; it belongs to the one task that
 * sends it.
 *
 * Formats (index = signal index of the frame; 0 and 1 are the E2E header Crc and Counter,
 * ignored by encode and pack):
 * - fx: firmware fixed point, int32_t: Q24 m or m/s^2, Q30 quaternion, kPa Q16, plain int.
 * - raw: the signal's raw integer, int32_t; signed signals sign-extended; a float32 signal
 *   holds its IEEE-754 bit pattern as int32_t (the Python holds the same 32 bits as an int
 *   0..2^32-1: equal modulo 2^32).
 * - buf: the frame's bytes, Intel bit order (bit b of the frame is bit b & 7 of byte b >> 3);
 *   encode and pack write exactly `length` bytes.
 *
 * Bit-exact with the Python (tests/test_c_codec.py) on every frame of firmware/frames.py and
 * on any int32 fx and raw. The C's fixed types set a domain the Python's ints do not have:
 * - round_shift: |x| < 2^62, -62 <= n <= 62 and the result within int64;
 * - fixed_to_f32: 0 <= frac_bits <= 126 (where the Python's result is a float32 pattern;
 *   elsewhere the two agree modulo 2^32);
 * - to_fixed: raw << shift within int32 for raw as unpack gives it (17-bit raw << 14 at
 *   most in the protocol); beyond, the C saturates to int32 where the Python's int grows;
 * - codecs: shifts within -31..31 (the protocol's are 0..14), integer signals of at most
 *   32 bits signed or 31 bits unsigned (the protocol's have 17 or fewer), float32 signals
 *   of 32 bits, frames of at most CODEC_BYTES_MAX bytes and CODEC_SIGNALS_MAX signals
 *   (ModuleStatus has 8 signals; the FD tip frame is 16 bytes).
 */
#ifndef SOFTARM_CODEC_H
#define SOFTARM_CODEC_H

#include <stdint.h>

#define CODEC_SIGNALS_MAX 9 /* signals of one frame, E2E header included (ModuleStatus) */
#define CODEC_BYTES_MAX 16  /* bytes of one frame (the FD tip frame; classic frames are 8) */
#define CODEC_HEADER_SIGNALS 2 /* Crc and Counter */
#define F32_SIGN 0x80000000u
#define F32_MANT_MASK 0x7FFFFFu
#define F32_HIDDEN 0x800000u
#define F32_EXP_BIAS 127

struct frame_codec {
    uint8_t length;                          /* bytes, <= CODEC_BYTES_MAX */
    uint8_t n_signals;                       /* <= CODEC_SIGNALS_MAX */
    uint8_t start[CODEC_SIGNALS_MAX];        /* LSB bit position (Intel) */
    uint8_t size[CODEC_SIGNALS_MAX];         /* bits */
    uint8_t is_signed[CODEC_SIGNALS_MAX];    /* 1: two's complement, sign-extended by unpack */
    uint8_t is_float[CODEC_SIGNALS_MAX];     /* 1: IEEE-754 float32 (FD tip frame) */
    uint8_t wraps[CODEC_SIGNALS_MAX];        /* 1: rolling counter, packed modulo 2^size */
    int8_t shift[CODEC_SIGNALS_MAX];         /* fx -> raw right shift (fw_frac_bits - frac_bits) */
    uint8_t fw_frac_bits[CODEC_SIGNALS_MAX]; /* fractional bits of the firmware's fx */
    int32_t raw_min[CODEC_SIGNALS_MAX];      /* valid raw range; float32: fixed point (fx) */
    int32_t raw_max[CODEC_SIGNALS_MAX];
};

struct tx_frame {
    const struct frame_codec *codec; /* the frame's layout: const data (flash) */
    int32_t can_id;                  /* 11-bit identifier, also the E2E data ID */
    int32_t counter;                 /* alive counter of the last frame packed (starts at 14) */
    uint8_t buf[CODEC_BYTES_MAX];    /* send buf[0 .. codec->length - 1] with ID can_id */
};

/* round-half-up arithmetic shift right by n bits (n <= 0: exact left shift) */
int64_t round_shift(int64_t x, int n);
/* index of the highest set bit of 0 < x (0 for x = 0, as the Python) */
int32_t msb_index(uint32_t x);
/* float32 bit pattern of fx * 2^-frac_bits, round-half-to-even (exact for |fx| < 2^24) */
uint32_t fixed_to_f32(int32_t fx, int frac_bits);
/* fixed point (frac_bits fractional bits) of a float32 pattern, round-half-up, saturated;
 * NaN and infinities saturate by sign, zero and subnormals give 0 */
int32_t f32_to_fixed(uint32_t bits, int frac_bits);
/* pack fx (saturated to each signal's range), then counter and CRC with data ID can_id;
 * returns the saturated count */
int frame_codec_encode(const struct frame_codec *codec, int32_t can_id, const int32_t *fx, uint8_t *buf, int32_t counter);
/* pack raw (integer signals saturate, rolling counters wrap), then counter and CRC */
int frame_codec_pack(const struct frame_codec *codec, int32_t can_id, const int32_t *raw, uint8_t *buf, int32_t counter);
/* every signal of buf (Crc and Counter included) into raw */
void frame_codec_unpack(const struct frame_codec *codec, const uint8_t *buf, int32_t *raw);
/* 1 if every signal of raw (from unpack) lies within its range (float32: finite, in range) */
int frame_codec_in_range(const struct frame_codec *codec, const int32_t *raw);
/* raw (from unpack) -> firmware fixed point fx, index by index */
void frame_codec_to_fixed(const struct frame_codec *codec, const int32_t *raw, int32_t *fx);
/* advance the counter, then encode / pack into tx->buf; returns the saturated count */
int tx_frame_encode(struct tx_frame *tx, const int32_t *fx);
int tx_frame_pack(struct tx_frame *tx, const int32_t *raw);

#endif
