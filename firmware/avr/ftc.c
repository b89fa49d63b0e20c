/*
 * ftc.c -- the FlightCtrl's failure-tolerant-control glue (issue 16 item 2).
 *
 * Information
 * -----------
 * Port of firmware/law/ftc.py; read that file for the why of each line (the
 * R/C switch, the measured rates wdot, pdot, qdot, rdot, the command, the
 * gates, the status byte, the mixer copy).  What C adds to compute the same bits:
 *
 *   * avr-gcc's int is 16 bits: the rate difference is formed in int32_t
 *     (two int16_t, below 2**17 in magnitude); the Python's sat16(d << 3) is
 *     a clamp of d to [-4096, 4095] and a 16-bit shift (rate_diff_q8);
 *   * the two scalings are 16x16 -> 32 products (both operands int16_t:
 *     the gyro and z sums, GYRO_TO_RATE_Q12 = 9929 and ACC_Z_TO_Q8 = 8368),
 *     below 2**29 in magnitude with the rounding term, so nothing wraps and the
 *     bits are firmware.cint.mulsr's; >> of a negative value is arithmetic in
 *     gcc, as firmware.cint.asr;
 *   * a byte-valued flag is true when non-zero, as the Python's truth test;
 *   * the state is updated in place; the previous rates and switch are read
 *     before they are replaced.
 */
#include "ftc.h"

#include <stddef.h>

#define AI inline __attribute__((always_inline))

/* KEEP: an empty asm that ends avr-gcc's folding of (v >> 8) >> n into one bit loop
 * (as in adaptive.c): the shift by 8 stays byte moves, only the rest loops. */
#define KEEP(v) __asm__("" : "+r"(v))

/* (int32_t)(((int32_t)x * k + (1L << (s - 1))) >> s) for int16_t x, k and 1 <= s <= 15 */
static AI int32_t mulsr16(int16_t x, int16_t k, uint8_t s)
{
	int32_t p = (int32_t)x * k + ((int32_t)1 << (s - 1u));
	if (s < 8u)
		return p >> s;
	p >>= 8;
	KEEP(p);
	return p >> (s - 8u);
}

static AI int16_t sat16(int32_t x)
{
	return (int16_t)(x < -32768L ? -32768L : (x > 32767L ? 32767L : x));
}

/* firmware.law.ftc.gyro_rate_q12: ring sum -> rad/s Q12, exactly as law_step scales it */
static AI int16_t gyro_rate_q12(int16_t sum)
{
	return sat16(mulsr16(sum, GYRO_TO_RATE_Q12, GYRO_TO_RATE_Q12_SHIFT));
}

/*
 * sat16((now - prev) << 3): Q12 per frame -> Q8 per second.  The difference d of two
 * int16_t needs 17 bits; d x 8 saturates exactly when d > 4095 (4096 x 8 = 32768)
 * or d < -4096 (-4096 x 8 = -32768 still fits), so d is clamped first and the
 * product, within int16_t, is a 16-bit shift (of the bits as uint16_t: a left shift
 * of a negative value is undefined in C99) instead of a 32-bit one.
 */
#define RATE_DIFF_MAX ((int32_t)(32767 >> FTC_RATE_DIFF_SHIFT))
#define RATE_DIFF_MIN (-RATE_DIFF_MAX - 1)
static AI int16_t rate_diff_q8(int16_t now, int16_t prev)
{
	int32_t d = (int32_t)now - prev;
	if (d > RATE_DIFF_MAX)
		return 32767;
	if (d < RATE_DIFF_MIN)
		return -32768;
	return (int16_t)(uint16_t)((uint16_t)(int16_t)d << FTC_RATE_DIFF_SHIFT);
}

/* the mixer fields of law_state_t are 24 consecutive int16_t, row-major as out->mix */
typedef char ftc_mix_is_contiguous[(offsetof(law_state_t, mix_6_3) -
				    offsetof(law_state_t, mix_1_0) ==
				    sizeof(int16_t) * 23u) && sizeof(((adaptive_outputs_t *)0)->mix) ==
					   sizeof(int16_t) * 24u
				   ? 1
				   : -1];

void ftc_reset(ftc_state_t *state)
{
	state->rate_p_q12 = 0;
	state->rate_q_q12 = 0;
	state->rate_r_q12 = 0;
	state->serial_on = 1;
	state->rc_on = 1;
	state->status = 0;
}

void ftc_frame(const ftc_inputs_t *in, ftc_state_t *state, adaptive_inputs_t *ada)
{
	/* 1. the R/C switch (rc_switch_on): always on without a channel, held while lost */
	uint8_t rc_on = state->rc_on;
	if (in->ch_adaptive == FTC_CH_NONE)
		rc_on = 1;
	else if (in->rc_ok)
		rc_on = in->stick > FTC_SWITCH_THRESHOLD ? 1 : 0;

	/* 2. measured rates */
	int16_t p = gyro_rate_q12(in->gyro_roll);
	int16_t q = gyro_rate_q12(in->gyro_pitch);
	int16_t r = gyro_rate_q12(in->gyro_yaw);
	ada->wdot_q8 = sat16(-(int32_t)G_Q8 + mulsr16(in->acc_z, ACC_Z_TO_Q8, ACC_Z_TO_Q8_SHIFT));
	ada->pdot_q8 = rate_diff_q8(p, state->rate_p_q12);
	ada->qdot_q8 = rate_diff_q8(q, state->rate_q_q12);
	ada->rdot_q8 = rate_diff_q8(r, state->rate_r_q12);

	/* 3. the command, absolute omega^2 Q4 */
	/* one assignment each: -Os makes memcpy a byte loop, twice the cycles */
	ada->u_q4[0] = in->w2_q4[0];
	ada->u_q4[1] = in->w2_q4[1];
	ada->u_q4[2] = in->w2_q4[2];
	ada->u_q4[3] = in->w2_q4[3];
	ada->u_q4[4] = in->w2_q4[4];
	ada->u_q4[5] = in->w2_q4[5];

	/* 4. the gates */
	uint8_t armed = in->armed ? 1 : 0;
	uint8_t in_air = in->in_air ? 1 : 0;
	uint8_t serial_on = state->serial_on ? 1 : 0;
	uint8_t rc = rc_on ? 1 : 0;
	uint8_t enabled = (uint8_t)(serial_on & rc);
	uint8_t saturated = (in->law_flags & FTC_SATURATED_FLAGS) ? 1 : 0;
	ada->armed = armed;
	ada->in_air = in_air;
	ada->enabled = enabled;
	ada->saturated = saturated;

	/* 5. the state */
	uint8_t status = FTC_STATE_FLYING;
	if (enabled)
		status |= FTC_STATE_ENABLED;
	if (serial_on)
		status |= FTC_STATE_SERIAL_ON;
	if (rc)
		status |= FTC_STATE_RC_ON;
	if (armed)
		status |= FTC_STATE_ARMED;
	if (in_air)
		status |= FTC_STATE_IN_AIR;
	if (saturated)
		status |= FTC_STATE_SATURATED;
	state->rate_p_q12 = p;
	state->rate_q_q12 = q;
	state->rate_r_q12 = r;
	state->rc_on = rc_on;
	state->status = status;
}

/*
 * The 48 bytes one at a time, ld X+ / st Z+ (4 cycles a byte), in inline assembly:
 * -Os makes memcpy a counted loop, and C copies (bytes or int16_t) come out as
 * displacement loads with the X pointer stepped by adiw between the stores, about
 * half as fast again.  The law's 24 fields are consecutive, row-major as out->mix
 * (checked at compile time above).
 */
void ftc_publish(const adaptive_outputs_t *out, law_state_t *ls)
{
	const uint8_t *s = (const uint8_t *)&out->mix[0][0];
	uint8_t *d = (uint8_t *)&ls->mix_1_0;
	__asm__ volatile(".rept 48\n\t"
			 "ld __tmp_reg__, X+\n\t"
			 "st Z+, __tmp_reg__\n\t"
			 ".endr"
			 : "+x"(s), "+z"(d)
			 :
			 : "memory");
}
