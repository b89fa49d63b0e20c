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
 *     before they are replaced;
 *   * the reversible rotor (NOT THE HARDWARE): its mixing is law.c's, sums in
 *     uint32_t (the Python's wrap32), each product int16 x int16 exact in int32; its
 *     setpoint map is law.c's line for line (law_isqrt32 from law.c), so that one
 *     w2 gives the setpoint law_step would give it.
 */
#include "ftc.h"

#include "law.h"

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

/* v >> s (arithmetic) as byte moves plus at most 7 single-bit steps (law.c's asr32) */
static AI int32_t asr32(int32_t v, uint8_t s)
{
	if (s >= 16u) {
		int16_t h = (int16_t)(v >> 16);
		KEEP(h);
		return (int32_t)(int16_t)(h >> (s - 16u));
	}
	if (s >= 8u) {
		v >>= 8;
		KEEP(v);
		return v >> (s - 8u);
	}
	return v >> s;
}

/* law.c's mulsr: (int32_t)((x * k + 2**(s-1)) >> s) in uint32_t, for 1 <= s */
static AI int32_t mulsr32(int32_t x, int32_t k, uint8_t s)
{
	uint32_t p = (uint32_t)x * (uint32_t)k;
	p += (uint32_t)1 << (s - 1u);
	return asr32((int32_t)p, s);
}

static AI int32_t clamp32(int32_t x, int32_t lo, int32_t hi)
{
	return x < lo ? lo : (x > hi ? hi : x);
}

/* firmware.law.ftc.battery_q14: law_step's battery compensation V0 / V, Q14 */
static int32_t battery_q14(uint16_t battery_mv)
{
	if (battery_mv == 0)
		return 1L << 14;
	int32_t vb = clamp32(battery_mv, BATT_MIN_MV, BATT_MAX_MV);
	int32_t x = mulsr32(vb - BATT_NOMINAL_MV, BATT_DV_TO_Q15, BATT_DV_TO_Q15_SHIFT);
	return (1L << 14) - (x >> 1) + mulsr32(x, x, 16);
}

/* firmware.law.ftc.setpoint_of: law_step's setpoint of 0 <= w2 <= WSQ_MAX_Q4; *top set at SP_MAX */
static uint8_t setpoint_of(int32_t w2, int32_t batt_q14, uint8_t *top)
{
	int32_t omega_q2 = law_isqrt32((uint32_t)w2);
	int32_t mv = mulsr32(omega_q2, SP_KE_MV, SP_KE_MV_SHIFT) +
		     mulsr32(w2 >> SP_WSQ_SHIFT, SP_KR_MV, SP_KR_MV_SHIFT) + SP_I0_MV;
	int32_t sp_q4 = mulsr32(mv, SP_PER_MV_Q4, SP_PER_MV_Q4_SHIFT);
	int32_t sp = (mulsr32(sp_q4, batt_q14, 14) + 8) >> 4;
	if (sp >= SP_MAX) {
		*top = 1;
		return (uint8_t)SP_MAX;
	}
	if (sp < SP_MIN_RUNNING)
		return (uint8_t)SP_MIN_RUNNING;
	return (uint8_t)sp;
}

/*
 * The reversible rotor's signed command (firmware.law.ftc.ftc_frame): law.c's
 * mixing of the four commands with the kept row, clipped to +-WSQ_MAX_Q4; the
 * setpoint of its magnitude and the direction go into the state.  Out of line: it
 * runs only with a reversible rotor configured (NOT THE HARDWARE).
 */
static __attribute__((noinline)) int32_t rev_command(const ftc_inputs_t *in, ftc_state_t *state)
{
	/* int16 x int16: mulsr16 is mulsr's bits (the product is exact in int32_t) */
	int32_t v = (int32_t)((uint32_t)mulsr16(in->cmd_az_q8, state->rev_m0, MIX_SHIFT_0) +
			      (uint32_t)mulsr16(in->cmd_pdot_q8, state->rev_m1, MIX_SHIFT_1) +
			      (uint32_t)mulsr16(in->cmd_qdot_q8, state->rev_m2, MIX_SHIFT_2) +
			      (uint32_t)mulsr16(in->cmd_rdot_q8, state->rev_m3, MIX_SHIFT_3));
	uint8_t sat = 0;
	if (v >= WSQ_MAX_Q4) {
		v = WSQ_MAX_Q4;
		sat = 1;
	} else if (v <= -WSQ_MAX_Q4) {
		v = -WSQ_MAX_Q4;
		sat = 1;
	}
	state->rev_sp = setpoint_of(v < 0 ? -v : v, battery_q14(in->battery_mv), &sat);
	state->rev_dir = v < 0 ? 1 : 0;
	state->rev_sat = sat;
	return v;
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
	state->rev_on = 0;
	state->rev_rotor = 0;
	state->rev_m0 = 0;
	state->rev_m1 = 0;
	state->rev_m2 = 0;
	state->rev_m3 = 0;
	state->rev_sp = 0;
	state->rev_dir = 0;
	state->rev_sat = 0;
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
	/* the reversible rotor, mixed signed (NOT THE HARDWARE) */
	uint8_t n = state->rev_rotor;
	if (state->rev_on && n >= 1u && n <= 6u) {
		ada->u_q4[n - 1u] = rev_command(in, state);
	} else {
		state->rev_sp = 0;
		state->rev_dir = 0;
		state->rev_sat = 0;
	}
	state->rev_rotor = in->rev_rotor;

	/* 4. the gates */
	uint8_t armed = in->armed ? 1 : 0;
	uint8_t in_air = in->in_air ? 1 : 0;
	uint8_t serial_on = state->serial_on ? 1 : 0;
	uint8_t rc = rc_on ? 1 : 0;
	uint8_t enabled = (uint8_t)(serial_on & rc);
	uint8_t saturated = ((in->law_flags & FTC_SATURATED_FLAGS) || state->rev_sat) ? 1 : 0;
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
void ftc_publish(const adaptive_outputs_t *out, law_state_t *ls, ftc_state_t *fs)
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
	/* the reversible rotor's decision for the next frame (NOT THE HARDWARE) */
	uint8_t n = fs->rev_rotor;
	uint8_t on = 0;
	if (n >= 1u && n <= 6u) {
		uint8_t opp = n <= 3u ? (uint8_t)(n + 3u) : (uint8_t)(n - 3u);
		on = out->lam_q14[opp - 1u] < REVERSE_BELOW_Q14 ? 1 : 0;
	}
	fs->rev_on = on;
	if (on) {
		int16_t *row = &ls->mix_1_0 + 4u * (n - 1u);
		fs->rev_m0 = out->mix[n - 1u][0];
		fs->rev_m1 = out->mix[n - 1u][1];
		fs->rev_m2 = out->mix[n - 1u][2];
		fs->rev_m3 = out->mix[n - 1u][3];
		row[0] = 0;
		row[1] = 0;
		row[2] = 0;
		row[3] = 0;
	} else {
		fs->rev_m0 = 0;
		fs->rev_m1 = 0;
		fs->rev_m2 = 0;
		fs->rev_m3 = 0;
	}
}
