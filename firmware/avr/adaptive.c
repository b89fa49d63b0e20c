/*
 * adaptive.c -- the failure-tolerant adaptive law (thesis 3.9/3.10, 3.40/3.41, 3.42).
 *
 * Information
 * -----------
 * Port of firmware/law/adaptive.py; read that file for the why of each line
 * (lagged model, measurement filter, closed-form h(e), gated 3.41 with the
 * protected inverse, the mixer 3.42 solved one stage per slot, the 16-frame
 * schedule).  What C adds to compute the same bits, and cheaply (the cycle
 * budget: docs/control.md, "C twin and cost on simavr"):
 *
 *   * avr-gcc's int is 16 bits: every sum is int32_t with the first operand
 *     cast; products that the Python bounds below 2**30 are 16x16 -> 32 where
 *     the operands fit int16_t (each site says why); the solve's 64-bit
 *     products (mulsr64) are built from 16x16 pieces and read out by bytes,
 *     never with libgcc's 64-bit multiply and shifts;
 *   * -Os makes every 32-bit shift that is not a multiple of 8 a bit loop: the
 *     shifts are split into byte moves (KEEP stops gcc from re-merging them) and
 *     16-bit pieces where the result fits; rows of constant tables (E2, HE_COEF,
 *     the shifts) are unrolled in always_inline helpers so they fold;
 *   * recip30 starts from a generated seed table and takes one Newton step
 *     (exact for every divisor: the generator proves it, the harness checks it);
 *   * where the Python wraps (wrap32) the C adds or subtracts in uint32_t,
 *     whose wrap-around is defined, and converts back (gcc: modulo 2**32);
 *   * >> of a negative value is arithmetic in gcc, as firmware.cint.asr;
 *   * the state is updated in place; every field read as "previous" is
 *     read before it is replaced, as in the Python's copy.
 */
#include "adaptive.h"

#include <avr/pgmspace.h>
#include <string.h>

#include "law_constants.h"

#define N_ROTORS 6
#define MIX_COLS 4

#define AFLAG_ADAPTED ((uint8_t)1)
#define AFLAG_PUBLISHED ((uint8_t)2)
#define AFLAG_SINGULAR ((uint8_t)4)
#define AFLAG_CLIP ((uint8_t)8)
#define AFLAG_CLAMP ((uint8_t)16)

/*
 * The RAM parameter table (adaptive.py adaptive_table / factory_table): the factory
 * settings' table, the generated constants, until adaptive_set_table converts the
 * settings (boot, an accepted 's', motors stopped).
 */
adaptive_table_t ada_table = {TG,
			      TG_SHIFT,
			      EPS_RU,
			      INV_EPS_Q14,
			      INV_EPS_Q14_SHIFT,
			      LAMBDA_MIN_Q16,
			      LAMBDA_MAX_Q16,
			      ABANDON_Q14,
			      (int32_t)1 << (TG_SHIFT - 1),
			      INV_EPS_Q14_SHIFT ? (int32_t)1 << (INV_EPS_Q14_SHIFT - 1) : 0};
/* 1 while ada_table is the factory table in every field 3.41 reads (update_341) */
static uint8_t ada_factory = 1;

static const int16_t nominal[MIXERS_LEN] = MIXERS_INIT;
static const int8_t e2[E2_LEN] = E2_INIT;
static const int8_t he_coef[HE_COEF_LEN] = HE_COEF_INIT;
static const uint16_t recip_seed[RECIP_SEED_LEN] PROGMEM = RECIP_SEED_INIT;
#define RECIP_NUM_30 ((uint32_t)0x3FFFFFFFUL) /* 2**30 - 1 (firmware.cint.RECIP_NUM) */
static const int16_t pred_k[4] = {PRED_W, PRED_P, PRED_Q, PRED_R};
static const uint8_t pred_s[4] = {PRED_W_SHIFT, PRED_P_SHIFT, PRED_Q_SHIFT, PRED_R_SHIFT};
static const int16_t x_k[4] = {X_W, X_P, X_Q, X_R};
static const uint8_t x_s[4] = {X_W_SHIFT, X_P_SHIFT, X_Q_SHIFT, X_R_SHIFT};
static const int32_t mixc_k[4] = {MIXC_0, MIXC_1, MIXC_2, MIXC_3};
static const uint8_t mixc_s[4] = {MIXC_0_SHIFT, MIXC_1_SHIFT, MIXC_2_SHIFT, MIXC_3_SHIFT};
/* index of the upper-triangle entry (a, b) of the work matrix in state->n */
static const uint8_t nidx[4][4] = {{0, 1, 2, 3}, {1, 4, 5, 6}, {2, 5, 7, 8}, {3, 6, 8, 9}};

#define AI inline __attribute__((always_inline))

/*
 * Shifts.  avr-gcc -Os turns every constant shift of an int32_t that is not a
 * multiple of 8 into a loop of one bit per pass (6 cycles a bit), and folds
 * (v >> 8) >> 6 back into one loop of 14.  KEEP is an empty asm that takes the
 * value in and out of registers: it ends the folding, so a shift by 8 or 16 stays
 * the byte moves it is, and only the remainder loops (or a 16-bit shift does).
 */
#define KEEP(v) __asm__("" : "+r"(v))

static AI int32_t sr8(int32_t v)
{
	v >>= 8;
	KEEP(v);
	return v;
}

static AI int16_t sr16(int32_t v)
{
	int16_t h = (int16_t)(v >> 16);
	KEEP(h);
	return h;
}

/* v >> s (arithmetic), byte moves first */
static AI int32_t asr32(int32_t v, uint8_t s)
{
	if (s >= 16u)
		return (int32_t)(int16_t)(sr16(v) >> (s - 16u));
	if (s >= 8u)
		return sr8(v) >> (s - 8u);
	return v >> s;
}

/*
 * v >> s for 8 <= s <= 16 where the result fits int16_t (each caller says why):
 * v = h 2**16 + m 2**8 + l gives v >> s = h 2**(16-s) + (m >> (s-8)), the second
 * term below 2**(16-s), so the two are one 16-bit word and no 32-bit shift is done.
 */
static AI int16_t asr32_16(int32_t v, uint8_t s)
{
	uint16_t h = (uint16_t)sr16(v);
	uint8_t m = (uint8_t)sr8(v);
	return (int16_t)((uint16_t)(h << (16u - s)) | (uint8_t)(m >> (s - 8u)));
}

/* v >> s for 0 <= s <= 8 where the result fits int16_t: as asr32_16, h = v >> 8 */
static AI int16_t asr32_16lo(int32_t v, uint8_t s)
{
	uint16_t h = (uint16_t)sr8(v);
	uint8_t m = (uint8_t)v;
	if (s == 0)
		return (int16_t)v;
	return (int16_t)((uint16_t)(h << (8u - s)) | (uint8_t)(m >> s));
}

/* 16x16 -> 32 unsigned product (libgcc __umulhisi3) */
static AI uint32_t umul16(uint16_t a, uint16_t b)
{
	/*
	 * Four MULs inline: avr-gcc -Os otherwise widens both operands and calls the
	 * 32x32 __mulsi3 (about 45 cycles plus the moves) for this product.
	 */
	uint32_t p;
	__asm__("mul %A1, %A2\n\t"
		"movw %A0, r0\n\t"
		"mul %B1, %B2\n\t"
		"movw %C0, r0\n\t"
		"mul %A1, %B2\n\t"
		"add %B0, r0\n\t"
		"adc %C0, r1\n\t"
		"clr r1\n\t"
		"adc %D0, r1\n\t"
		"mul %B1, %A2\n\t"
		"add %B0, r0\n\t"
		"adc %C0, r1\n\t"
		"clr r1\n\t"
		"adc %D0, r1"
		: "=&r"(p)
		: "r"(a), "r"(b));
	return p;
}

/* (int32_t)(((int32_t)x * k + (1L << (s - 1))) >> s), or x * k for s == 0 */
static AI int32_t mulsr(int32_t x, int32_t k, uint8_t s)
{
	uint32_t p = (uint32_t)x * (uint32_t)k;
	if (s == 0)
		return (int32_t)p;
	p += (uint32_t)1 << (s - 1u);
	return asr32((int32_t)p, s);
}

/*
 * mulsr for two int16_t operands: a 16x16 -> 32 multiply (__mulhisi3) instead of
 * the 32x32 one.  Same bits as mulsr wherever the Python's operands fit int16_t
 * (each call site says why), since then |x k| < 2**30 and nothing wraps.
 */
static AI int32_t mulsr16(int16_t x, int16_t k, uint8_t s)
{
	int32_t p = (int32_t)x * k;
	return asr32(p + ((int32_t)1 << (s - 1u)), s);
}

/* acc + c v for c in {0, +-1, +-2, +-4} (the entries of E2 and their products), no multiply */
static inline __attribute__((always_inline)) int32_t addmul_small(int32_t acc, int8_t c, int32_t v)
{
	if (c < 0) {
		c = (int8_t)-c;
		v = -v;
	}
	if (c == 0)
		return acc;
	if (c >= 2)
		v <<= 1;
	if (c == 4)
		v <<= 1;
	return acc + v;
}

/*
 * The 64-bit products of the solve without libgcc's 64-bit multiply and shifts
 * (several hundred cycles each on the AVR): the exact product as hi:lo from
 * 16x16 -> 32 pieces, then the rounded shift read out of its bytes.  Same bits as
 * firmware.cint.mulsr64 for every int32 a, b and 1 <= s <= 40 (the law uses
 * s <= 27): (v + 2**(s-1)) >> s = ((v >> (s-1)) + 1) >> 1, of which only bits
 * 0..32 of v >> (s-1) reach the int32 result.
 */
static AI int32_t wide_sr(uint32_t lo, int32_t hi, uint8_t s)
{
	/* v = the 40 bits from bit 8 q of hi:lo (sign-extended), q = (s - 1) / 8 <= 4 */
	uint32_t v;
	uint8_t top;
	uint8_t sx = (uint8_t)(hi < 0 ? 0xFFu : 0u);
	switch ((uint8_t)((s - 1u) >> 3)) {
	case 0:
		v = lo;
		top = (uint8_t)hi;
		break;
	case 1:
		v = (lo >> 8) | ((uint32_t)hi << 24);
		top = (uint8_t)((uint32_t)hi >> 8);
		break;
	case 2:
		v = (lo >> 16) | ((uint32_t)hi << 16);
		top = (uint8_t)((uint32_t)hi >> 16);
		break;
	case 3:
		v = (lo >> 24) | ((uint32_t)hi << 8);
		top = (uint8_t)((uint32_t)hi >> 24);
		break;
	default:
		v = (uint32_t)hi;
		top = sx;
		break;
	}
	for (uint8_t m = (uint8_t)((s - 1u) & 7u); m; m--) {
		v >>= 1;
		if (top & 1u)
			v |= 0x80000000UL;
		top >>= 1;
	}
	v++; /* t = v + 2**32 (top & 1); (t + 1) >> 1, modulo 2**32 */
	if (v == 0)
		top++;
	v >>= 1;
	if (top & 1u)
		v |= 0x80000000UL;
	return (int32_t)v;
}

/*
 * mulsr64(a, b, s) for int32 a, b: |a| |b| from four unsigned 16x16 pieces (two when
 * |b| < 2**16), the 64-bit negation when the signs differ, then wide_sr.
 */
static AI int32_t mulsr64(int32_t a, int32_t b, uint8_t s)
{
	uint8_t neg = 0;
	uint32_t ua = (uint32_t)a, ub = (uint32_t)b;
	if (a < 0) {
		ua = 0u - ua;
		neg = 1;
	}
	if (b < 0) {
		ub = 0u - ub;
		neg ^= 1u;
	}
	uint16_t al = (uint16_t)ua, ah = (uint16_t)(ua >> 16);
	uint16_t bl = (uint16_t)ub, bh = (uint16_t)(ub >> 16);
	uint32_t lo = umul16(al, bl);
	uint32_t hi = umul16(ah, bl);
	uint32_t mid = (hi << 16);
	hi >>= 16;
	lo += mid;
	if (lo < mid)
		hi++;
	if (bh) {
		hi += umul16(ah, bh);
		uint32_t x = umul16(al, bh);
		mid = x << 16;
		hi += x >> 16;
		lo += mid;
		if (lo < mid)
			hi++;
	}
	if (neg) {
		lo = 0u - lo;
		hi = lo ? ~hi : 0u - hi;
	}
	return wide_sr(lo, (int32_t)hi, s);
}

/* mulsr64(a, b, s) for 0 <= b < 2**16: two pieces */
static AI int32_t mulsr64_u16(int32_t a, uint16_t b, uint8_t s)
{
	uint8_t neg = 0;
	uint32_t ua = (uint32_t)a;
	if (a < 0) {
		ua = 0u - ua;
		neg = 1;
	}
	uint32_t lo = umul16((uint16_t)ua, b);
	uint32_t x = umul16((uint16_t)(ua >> 16), b);
	uint32_t mid = x << 16;
	uint32_t hi = x >> 16;
	lo += mid;
	if (lo < mid)
		hi++;
	if (neg) {
		lo = 0u - lo;
		hi = lo ? ~hi : 0u - hi;
	}
	return wide_sr(lo, (int32_t)hi, s);
}

static inline int32_t clamp32(int32_t x, int32_t lo, int32_t hi)
{
	return x < lo ? lo : (x > hi ? hi : x);
}

static inline int16_t sat16(int32_t x)
{
	return (int16_t)clamp32(x, -32768L, 32767L);
}

static inline int32_t abs32(int32_t x)
{
	return x < 0 ? -x : x;
}

static inline int32_t wadd32(int32_t a, int32_t b)
{
	return (int32_t)((uint32_t)a + (uint32_t)b);
}

uint16_t adaptive_recip30(uint16_t d)
{
	/*
	 * floor((2**30 - 1) / d) (firmware.cint.recip30) without a bit-by-bit division:
	 * a seed t for d's top byte (RECIP_SEED, within 129 of the quotient), one Newton
	 * step with t / 2**30 for 1/d, then one correction by the remainder; the
	 * generator (recip_seeds) proves the step lands within one of the quotient for
	 * every d.  |e| < 2**22, t < 2**15: the products are 16x16.
	 */
	uint16_t t = pgm_read_word(&recip_seed[(uint8_t)(d >> 8) - 128u]);
	int32_t e = (int32_t)(RECIP_NUM_30 - umul16(t, d));
	int16_t eh = (int16_t)(sr8(e) >> 1);                        /* e >> 9, |.| < 2**13 */
	int16_t step = (int16_t)(sr16((int32_t)eh * (int16_t)t) >> 5); /* >> 21 */
	uint16_t q = (uint16_t)(t + step);
	int32_t r = (int32_t)(RECIP_NUM_30 - umul16(q, d));
	if (r < 0)
		q--;
	else if (r >= (int32_t)d)
		q++;
	return q;
}

uint16_t adaptive_recip_norm(uint32_t v, uint8_t *e)
{
	/* the same d and n as firmware.cint.recip_norm, whole bytes first */
	int8_t n = 0;
	while (v >= 0x1000000UL) {
		v >>= 8;
		n += 8;
	}
	while (v >= 0x10000UL) {
		v >>= 1;
		n++;
	}
	uint16_t d = (uint16_t)v;
	if (d < 0x80u) {
		d = (uint16_t)(d << 8);
		n -= 8;
	}
	while (d < 0x8000u) {
		d = (uint16_t)(d << 1);
		n--;
	}
	*e = (uint8_t)(30 + n);
	return adaptive_recip30(d);
}

void adaptive_set_table(uint16_t gamma_q8, uint16_t eps_ru, uint16_t lambda_min_q14,
			uint16_t lambda_max_q14, uint16_t abandon_q14)
{
	/*
	 * adaptive.py adaptive_table, the same integers: gamma normalised into a 14-bit
	 * mantissa by left shifts (exact); 2**14 / eps rounded half up by two divisions
	 * per try of the shift (libgcc's, once per settings change, never in the frame);
	 * the clamps Q14 -> Q16.  Inputs within SETTINGS_LIMITS (eeprom.validate).
	 */
	uint16_t tg = gamma_q8;
	uint8_t tg_shift = GAMMA_Q8_TG_SHIFT;
	while (tg > 0u && (uint32_t)tg << 1 <= (uint32_t)TABLE_MANT_MAX) {
		tg = (uint16_t)(tg << 1);
		tg_shift++;
	}
	uint32_t half = eps_ru >> 1;
	uint8_t s = 0;
	while ((((uint32_t)1 << (15u + s)) + half) / eps_ru <= (uint32_t)TABLE_MANT_MAX)
		s++;
	ada_table.tg = (int16_t)tg;
	ada_table.tg_shift = tg_shift;
	ada_table.eps_ru = (int16_t)eps_ru;
	ada_table.inv_eps_q14 = (int16_t)((((uint32_t)1 << (14u + s)) + half) / eps_ru);
	ada_table.inv_eps_shift = s;
	ada_table.lambda_min_q16 = (int32_t)lambda_min_q14 << 2;
	ada_table.lambda_max_q16 = (int32_t)lambda_max_q14 << 2;
	ada_table.abandon_q14 = (int16_t)abandon_q14;
	ada_table.tg_round = (int32_t)1 << (tg_shift - 1u);
	ada_table.inv_eps_round = s ? (int32_t)1 << (s - 1u) : 0;
	/* 3.41's compiled path (update_341) when the table is the factory one */
	ada_factory = (uint8_t)(ada_table.tg == TG && ada_table.tg_shift == TG_SHIFT &&
				ada_table.eps_ru == EPS_RU && ada_table.inv_eps_q14 == INV_EPS_Q14 &&
				ada_table.inv_eps_shift == INV_EPS_Q14_SHIFT &&
				ada_table.lambda_min_q16 == LAMBDA_MIN_Q16 &&
				ada_table.lambda_max_q16 == LAMBDA_MAX_Q16);
}

void adaptive_reset(adaptive_state_t *st)
{
	uint8_t *p = (uint8_t *)st;
	for (uint16_t n = 0; n < sizeof(*st); n++)
		p[n] = 0;
	for (uint8_t i = 0; i < N_ROTORS; i++)
		st->lam_q16[i] = LAMBDA_ONE_Q16;
	for (uint8_t i = 0; i < N_ROTORS; i++)
		for (uint8_t j = 0; j < MIX_COLS; j++) {
			st->mix[i][j] = nominal[MIX_COLS * i + j];
			st->next[i][j] = nominal[MIX_COLS * i + j];
		}
}

/* |a - b| of two int16_t, exact in uint16_t */
static inline uint16_t absdiff16(int16_t a, int16_t b)
{
	return a >= b ? (uint16_t)((uint16_t)a - (uint16_t)b) : (uint16_t)((uint16_t)b - (uint16_t)a);
}

/* mulsr(x, k, s) for |x| < 2**17 and 0 <= k < 2**15 (|x k| < 2**32 before the sign) */
static AI int32_t mulsr_small(int32_t x, uint16_t k, uint8_t s)
{
	uint32_t ux = x < 0 ? 0u - (uint32_t)x : (uint32_t)x;
	uint32_t p = umul16((uint16_t)ux, k);
	if ((uint16_t)(ux >> 16))
		p += (uint32_t)k << 16;
	int32_t sp = x < 0 ? (int32_t)(0u - p) : (int32_t)p;
	return asr32(sp + ((int32_t)1 << (s - 1u)), s);
}

/* x_a of h(e): clamp(mulsr(e_a, X_a, S_a), +-X_MAX); inlined with a constant a */
static AI int16_t he_x(const int16_t eh[4], uint8_t a)
{
	return (int16_t)clamp32(mulsr16(eh[a], x_k[a], x_s[a]), -X_MAX, X_MAX);
}

/* the j-th usable d of candidate k (d = HE_COEF x), inlined with constants k, j */
static AI int16_t he_d(const int16_t x[4], uint8_t k, uint8_t j)
{
	uint8_t n = 0;
	for (uint8_t a = 0; a < 3; a++) {
		int8_t c = he_coef[3 * a + k];
		if (c == 0)
			continue;
		if (n++ != j)
			continue;
		int16_t v = x[a + 1];
		if (c < 0)
			v = (int16_t)-v;
		if (c == 2 || c == -2)
			v = (int16_t)(v << 1);
		return v;
	}
	return 0;
}

/* number of usable rows of candidate k (2 or 3), a constant once inlined */
static AI uint8_t he_n(uint8_t k)
{
	return (uint8_t)((he_coef[k] != 0) + (he_coef[3 + k] != 0) + (he_coef[6 + k] != 0));
}

/*
 * Score (36 var(d) on |d_a - d_b| >> 3) and mean of candidate k, inlined with a
 * constant k: every x_a and d_a is within +-2 X_MAX = +-32000 (int16_t),
 * |d_a - d_b| within 64000 (uint16_t), its >> 3 within 8000.
 */
static AI int32_t he_score(const int16_t x[4], uint8_t k, int32_t *m)
{
	int16_t d0 = he_d(x, k, 0), d1 = he_d(x, k, 1);
	if (he_n(k) == 2) {
		uint16_t t = (uint16_t)(absdiff16(d0, d1) >> 3);
		uint32_t q = umul16(t, t);
		*m = ((int32_t)d0 + d1 + 1) >> 1; /* mulsr(., 1, 1) */
		return (int32_t)((q << 3) + q);
	}
	int16_t d2 = he_d(x, k, 2);
	uint16_t t0 = (uint16_t)(absdiff16(d0, d1) >> 3);
	uint16_t t1 = (uint16_t)(absdiff16(d0, d2) >> 3);
	uint16_t t2 = (uint16_t)(absdiff16(d1, d2) >> 3);
	*m = mulsr_small((int32_t)d0 + d1 + d2, INV3, INV3_SHIFT);
	return (int32_t)((umul16(t0, t0) + umul16(t1, t1) + umul16(t2, t2)) << 2);
}

/* h(e) of 3.40 (adaptive.py project_q10): returns k, sets *uk_out, *un_out. */
static __attribute__((noinline)) uint8_t project_q10(const int16_t eh[4], int16_t *uk_out, int16_t *un_out)
{
	int16_t x[4];
	x[0] = he_x(eh, 0);
	x[1] = he_x(eh, 1);
	x[2] = he_x(eh, 2);
	x[3] = he_x(eh, 3);
	int32_t s_val = HE_W_SIGN * x[0];
	int32_t var[3], m[3];
	var[0] = he_score(x, 0, &m[0]);
	var[1] = he_score(x, 1, &m[1]);
	var[2] = he_score(x, 2, &m[2]);
	/* the Python's scan order 0..5: candidates k, then k + 3 (exact negatives) */
	uint8_t best = 0;
	int32_t best_var = var[0];
	int16_t best_un = (int16_t)mulsr_small(s_val - m[0], INV6, INV6_SHIFT); /* |s - m| <= 48000 */
	int32_t best_m = m[0];
	for (uint8_t k = 1; k < N_ROTORS; k++) {
		uint8_t kk = k < 3 ? k : (uint8_t)(k - 3u);
		int32_t mk = k < 3 ? m[kk] : -m[kk];
		int32_t v = var[kk];
		if (v > best_var)
			continue;
		int16_t un = (int16_t)mulsr_small(s_val - mk, INV6, INV6_SHIFT);
		if (v < best_var || abs32(un) < abs32(best_un)) {
			best = k;
			best_var = v;
			best_un = un;
			best_m = mk;
		}
	}
	*uk_out = sat16((int32_t)best_un + best_m);
	*un_out = best_un;
	return best;
}

/*
 * mulsr(x, k, s) for int16_t x, k, a shift from the table (0 <= s <= 15) and its
 * rounding term rnd = 2**(s-1) (0 for s == 0: then the product itself): a 16x16
 * multiply (|x k| < 2**30 at every call).
 */
static AI int32_t mulsr16v(int16_t x, int16_t k, uint8_t s, int32_t rnd)
{
	return asr32((int32_t)x * k + rnd, s);
}

/*
 * 3.41 comes in two builds of the same source (the always_inline helpers below take a
 * constant fac): fac = 1 reads the generated constants, the factory table, exactly the
 * code of the compile-time build (its shifts unrolled into byte moves, its clamps
 * folded); fac = 0 reads ada_table (variable shifts, the table's rounding terms).
 * update_341 picks one by ada_factory, which adaptive_set_table sets when the table
 * it made equals the factory one in every field 3.41 reads.  Same bits either way.
 */
#define T_EPS(fac) ((fac) ? (int16_t)EPS_RU : ada_table.eps_ru)

/* e_u g(r, eps) of 3.10, Q14 (adaptive.py _ratio_q14) for -eps <= r <= ADA_R_MAX */
static AI int16_t ratio_pos_g(int16_t eu, int16_t r, uint8_t fac)
{
	if (r > T_EPS(fac)) {
		/*
		 * recip_norm of eps < r < 2**15 (r >= 2) normalised here in 16 bits: d = r 2**k,
		 * k = 1..14, e = 30 - k; then (eu rec + 2**(e-15)) >> (e-14), e - 14 = 16 - k:
		 * that is (p << k) >> 16 once |p| is below 2**(31-k), i.e. p >> 16 within
		 * +-2**(15-k) (otherwise the result saturates).
		 */
		uint16_t d = (uint16_t)r;
		uint8_t k = 0;
		while (d < 0x8000u) {
			d = (uint16_t)(d << 1);
			k++;
		}
		uint16_t rec = adaptive_recip30(d);                                  /* < 2**15 */
		int16_t lim = (int16_t)(0x8000u >> k);                   /* 2**(15-k), k >= 1 */
		int32_t p = (int32_t)eu * (int16_t)rec + (uint16_t)lim; /* |p| < 2**30 */
		int16_t h = sr16(p);
		if (h >= lim)
			return 32767;
		if (h < -lim)
			return -32768;
		for (uint8_t n = k; n; n--)
			p <<= 1;
		return sr16(p);
	}
	/* inv_eps_q14 <= 16384: |eu inv| < 2**29; |r| <= eps: |b| <= 2**14 + 3 */
	int16_t a;
	int32_t b;
	if (fac) {
		a = sat16(mulsr16(eu, INV_EPS_Q14, INV_EPS_Q14_SHIFT));
		b = mulsr16(r, INV_EPS_Q14, INV_EPS_Q14_SHIFT);
	} else {
		int16_t inv = ada_table.inv_eps_q14;
		uint8_t sh = ada_table.inv_eps_shift;
		int32_t rnd = ada_table.inv_eps_round;
		a = sat16(mulsr16v(eu, inv, sh, rnd));
		b = mulsr16v(r, inv, sh, rnd);
	}
	return sat16(mulsr16(a, (int16_t)b, 14));
}

static int16_t ratio_pos_fac(int16_t eu, int16_t r)
{
	return ratio_pos_g(eu, r, 1);
}

static int16_t ratio_pos_tab(int16_t eu, int16_t r)
{
	return ratio_pos_g(eu, r, 0);
}

/*
 * The same for |r| <= ADA_R_MAX: a reversing rotor (NOT THE HARDWARE) below -eps
 * gives sat16(-(e_u g(-r))), g being odd; -r fits int16_t (r >= -ADA_R_MAX), and the
 * negation of -32768 saturates to 32767 as the Python's sat16.
 */
static AI int16_t ratio_q14(int16_t eu, int16_t r, uint8_t fac)
{
	if (r < -T_EPS(fac)) {
		int16_t t = fac ? ratio_pos_fac(eu, (int16_t)-r) : ratio_pos_tab(eu, (int16_t)-r);
		return t == -32768 ? 32767 : (int16_t)-t;
	}
	return fac ? ratio_pos_fac(eu, r) : ratio_pos_tab(eu, r);
}

/*
 * mulsr(x, TG, TG_SHIFT) for |x TG| < 2**30; when TG = 2**t (the factory: 2**13, shift
 * 15) it is (x + 2**(TG_SHIFT-1-t)) >> (TG_SHIFT - t) exactly (x 2**t + 2**(S-1) is
 * 2**t (x + 2**(S-1-t))), which needs no multiply.  Constant-folded either way.
 */
static AI int32_t mulsr_tg(int32_t x)
{
	if ((TG & (TG - 1)) == 0 && TG > 0 && __builtin_ctzl(TG) < TG_SHIFT) {
		uint8_t sh = (uint8_t)(TG_SHIFT - __builtin_ctzl(TG));
		return (x + ((int32_t)1 << (sh - 1u))) >> sh;
	}
	return mulsr(x, TG, TG_SHIFT);
}

/*
 * The step of 3.41, mulsr(mulsr(lam14, ratio, 14), tg, tg_shift).  Factory (fac): when
 * TG = 2**t the two roundings are one: with p = lam14 ratio + 2**13 and h = TG_SHIFT - t,
 * floor((floor(p / 2**14) + 2**(h-1)) / 2**h) = floor((p + 2**(13+h)) / 2**(14+h))
 * (an integer added inside nested floors), which for h = 2 is the high word.  A table:
 * |mulsr(lam14, ratio, 14)| <= 65534 < 2**17, times tg (8192..16383) below 2**30, the
 * table's shift (12..24) and rounding term.
 */
static AI int32_t step_341(int16_t lam14, int16_t ratio, uint8_t fac)
{
	if (fac) {
		if ((TG & (TG - 1)) == 0 && TG > 0 && TG_SHIFT - __builtin_ctzl(TG) == 2) {
			int32_t p = (int32_t)lam14 * ratio + 8192;
			return sr16(p + 32768L);
		}
		return mulsr_tg(mulsr16(lam14, ratio, 14));
	}
	int32_t x = mulsr16(lam14, ratio, 14);
	uint16_t k = (uint16_t)ada_table.tg;
	uint32_t ux = x < 0 ? 0u - (uint32_t)x : (uint32_t)x;
	uint32_t p = umul16((uint16_t)ux, k);
	if ((uint16_t)(ux >> 16))
		p += (uint32_t)k << 16;
	int32_t sp = x < 0 ? (int32_t)(0u - p) : (int32_t)p;
	return asr32(sp + ada_table.tg_round, ada_table.tg_shift);
}

/* 3.41 for every rotor (slot 1), gated by the caller; returns AFLAG_CLAMP or 0 */
static AI uint8_t update_341_g(adaptive_state_t *s, const int16_t r[N_ROTORS], uint8_t fac)
{
	uint8_t flags = 0;
	int32_t lo = fac ? LAMBDA_MIN_Q16 : ada_table.lambda_min_q16;
	int32_t hi = fac ? LAMBDA_MAX_Q16 : ada_table.lambda_max_q16;
	for (uint8_t i = 0; i < N_ROTORS; i++) {
		int16_t eu = (i == s->he_k) ? s->he_uk : s->he_un;
		int16_t ratio = ratio_q14(eu, r[i], fac);
		/* |lam14 ratio| >> 14 < 2**16, times tg (< 2**14) < 2**30 */
		int32_t lam = s->lam_q16[i];
		int16_t lam14 = asr32_16lo(lam, 2); /* 0 <= lam <= lambda_max_q16 < 2**17 */
		lam += step_341(lam14, ratio, fac);
		if (lam <= lo) {
			lam = lo;
			flags = AFLAG_CLAMP;
		} else if (lam >= hi) {
			lam = hi;
			flags = AFLAG_CLAMP;
		}
		s->lam_q16[i] = lam;
	}
	return flags;
}

static __attribute__((noinline)) uint8_t update_341_fac(adaptive_state_t *s, const int16_t r[N_ROTORS])
{
	return update_341_g(s, r, 1);
}

static __attribute__((noinline)) uint8_t update_341_tab(adaptive_state_t *s, const int16_t r[N_ROTORS])
{
	return update_341_g(s, r, 0);
}

static AI uint8_t update_341(adaptive_state_t *s, const int16_t r[N_ROTORS])
{
	return ada_factory ? update_341_fac(s, r) : update_341_tab(s, r);
}

/* entry (a, b) of N2, inlined with constant a, b: the E2 products fold to shifts and adds */
static AI int32_t n2_entry(uint8_t a, uint8_t b, const int32_t mu[N_ROTORS])
{
	const int8_t *ra = &e2[N_ROTORS * a], *rb = &e2[N_ROTORS * b];
	int32_t acc = addmul_small(0, (int8_t)(ra[0] * rb[0]), mu[0]);
	acc = addmul_small(acc, (int8_t)(ra[1] * rb[1]), mu[1]);
	acc = addmul_small(acc, (int8_t)(ra[2] * rb[2]), mu[2]);
	acc = addmul_small(acc, (int8_t)(ra[3] * rb[3]), mu[3]);
	acc = addmul_small(acc, (int8_t)(ra[4] * rb[4]), mu[4]);
	return addmul_small(acc, (int8_t)(ra[5] * rb[5]), mu[5]);
}

/* mixer stage 0: snapshot (abandoned -> 0) and N2 = E2 diag(snap^2) E2^T, adds only */
static __attribute__((noinline)) void stage_snapshot(adaptive_state_t *s)
{
	int32_t mu[N_ROTORS];
	for (uint8_t i = 0; i < N_ROTORS; i++) {
		int16_t l14 = (int16_t)(s->lam_q16[i] >> 2);
		if (l14 < ada_table.abandon_q14)
			l14 = 0;
		s->snap_q14[i] = l14;
		mu[i] = ((int32_t)l14 * l14) >> 4; /* 16x16 */
	}
	s->n[0] = n2_entry(0, 0, mu);
	s->n[1] = n2_entry(0, 1, mu);
	s->n[2] = n2_entry(0, 2, mu);
	s->n[3] = n2_entry(0, 3, mu);
	s->n[4] = n2_entry(1, 1, mu);
	s->n[5] = n2_entry(1, 2, mu);
	s->n[6] = n2_entry(1, 3, mu);
	s->n[7] = n2_entry(2, 2, mu);
	s->n[8] = n2_entry(2, 3, mu);
	s->n[9] = n2_entry(3, 3, mu);
	s->solve_ok = 1;
	s->clip = 0;
}

/* mixer stages 1-4: one symmetric sweep pivot kp into -N2^-1 */
static __attribute__((noinline)) void stage_pivot(adaptive_state_t *s, uint8_t kp)
{
	int32_t piv = s->n[nidx[kp][kp]];
	if (piv < PIVOT_MIN_Q24) {
		s->solve_ok = 0;
		return;
	}
	uint8_t e;
	uint16_t rec = adaptive_recip_norm((uint32_t)piv, &e); /* piv >= 2**18: e in 33..45 */
	int32_t t[4] = {0, 0, 0, 0};
	for (uint8_t i = 0; i < 4; i++)
		if (i != kp)
			t[i] = mulsr64_u16(s->n[nidx[i][kp]], rec, (uint8_t)(e - 24u));
	for (uint8_t i = 0; i < 4; i++) {
		if (i == kp)
			continue;
		for (uint8_t j = i; j < 4; j++) {
			if (j == kp)
				continue;
			int32_t prod = mulsr64(s->n[nidx[i][kp]], t[j], 24);
			s->n[nidx[i][j]] = (int32_t)((uint32_t)s->n[nidx[i][j]] - (uint32_t)prod);
		}
	}
	for (uint8_t i = 0; i < 4; i++)
		if (i != kp)
			s->n[nidx[i][kp]] = t[i];
	s->n[nidx[kp][kp]] = -((int32_t)rec << (48u - e));
}

/* -N2^-1 (a, j) times column j's constant, inlined with a constant j (its shift) */
static AI int32_t g_entry(const adaptive_state_t *s, uint8_t a, uint8_t j)
{
	int32_t xa = (int32_t)(0u - (uint32_t)s->n[nidx[a][j]]);
	return mulsr64(xa, mixc_k[j], mixc_s[j]);
}

/* mixer stage 5: G = -N2^-1 times the column constants */
static __attribute__((noinline)) void stage_columns(adaptive_state_t *s)
{
	for (uint8_t a = 0; a < 4; a++) {
		s->g[a][0] = g_entry(s, a, 0);
		s->g[a][1] = g_entry(s, a, 1);
		s->g[a][2] = g_entry(s, a, 2);
		s->g[a][3] = g_entry(s, a, 3);
	}
}

/* y + c g modulo 2**32 for c in {0, +-1, +-2} (the Python's wrap32 sums) */
static AI uint32_t wterm(uint32_t y, int8_t c, uint32_t g)
{
	if (c == 0)
		return y;
	if (c == 2 || c == -2)
		g <<= 1;
	return c < 0 ? y - g : y + g;
}

/* row i of Lambda E2^T G (mixer stages 6, 7), inlined with a constant i: E2 folds */
static AI void mixer_row(adaptive_state_t *s, uint8_t i)
{
	uint16_t lam_s = (uint16_t)s->snap_q14[i]; /* 0 .. 24576 */
	for (uint8_t j = 0; j < MIX_COLS; j++) {
		uint32_t y = wterm(0, e2[i], (uint32_t)s->g[0][j]);
		y = wterm(y, e2[N_ROTORS + i], (uint32_t)s->g[1][j]);
		y = wterm(y, e2[2 * N_ROTORS + i], (uint32_t)s->g[2][j]);
		y = wterm(y, e2[3 * N_ROTORS + i], (uint32_t)s->g[3][j]);
		int32_t v = mulsr64_u16((int32_t)y, lam_s, 18);
		if (v > 32767L || v < -32768L)
			s->clip = 1;
		s->next[i][j] = sat16(v);
	}
}

/* mixer stages 6, 7: rows 1-3, 4-6 */
static __attribute__((noinline)) void stage_rows(adaptive_state_t *s, uint8_t first)
{
	if (first == 0) {
		mixer_row(s, 0);
		mixer_row(s, 1);
		mixer_row(s, 2);
	} else {
		mixer_row(s, 3);
		mixer_row(s, 4);
		mixer_row(s, 5);
	}
}

/*
 * One row of the model and its error filter (adaptive.py step 3), inlined with a
 * constant row a so that the E2 entries and the shifts are constants: the row sum
 * is adds only.  |sum2| <= 12 ADA_R_MAX < 2**19; meas - pred - err below 2**21.
 */
static AI int16_t model_axis(uint8_t a, const int16_t r[N_ROTORS], int16_t meas8, int32_t *errp,
			     int32_t react)
{
	const int8_t *row = &e2[N_ROTORS * a];
	int32_t sum2 = addmul_small(0, row[0], r[0]);
	sum2 = addmul_small(sum2, row[1], r[1]);
	sum2 = addmul_small(sum2, row[2], r[2]);
	sum2 = addmul_small(sum2, row[3], r[3]);
	sum2 = addmul_small(sum2, row[4], r[4]);
	sum2 = addmul_small(sum2, row[5], r[5]);
	int32_t pred = mulsr(sum2, pred_k[a], pred_s[a]);
	if (a == 3) /* the spin-up reaction: |react| < 2**17, REACT < 2**15 */
		pred += mulsr_small(react, REACT, REACT_SHIFT);
	int32_t meas = (int32_t)meas8 << 4;
	int32_t err = *errp;
	int32_t x = meas - pred - err;
	int16_t d;
	if (x >= (32768L << 2))
		d = 32767;
	else if (x < -(32768L << 2))
		d = -32768;
	else
		d = asr32_16lo(x, 2);
	err = err + mulsr16(d, MEAS, MEAS_SHIFT);
	*errp = err;
	if (err >= (32768L << 2))
		return 32767;
	if (err < -(32768L << 2))
		return -32768;
	return asr32_16lo(err, 2);
}

/*
 * step 2 (adaptive.py): r_i = lambda_hat_i ulag_i, then the lag takes the command;
 * returns this frame's lag steps weighted by E2's rdot row (the next frame's spin-up
 * reaction), |sum| <= 6 x 2 x 9,480 < 2**17
 */
static __attribute__((noinline)) int32_t frame_lag(const adaptive_inputs_t *in, adaptive_state_t *s, int16_t r[N_ROTORS])
{
	int16_t steps[N_ROTORS];
	for (uint8_t i = 0; i < N_ROTORS; i++) {
		int16_t l14 = (int16_t)(s->lam_q16[i] >> 2); /* 0 .. 24576 */
		int16_t ul = s->ulag[i]; /* RU, -ADA_R_MAX .. ADA_R_MAX (< 0: a reversing rotor) */
		/* r = clamp((ul l14 + 2**13) >> 14, +-ADA_R_MAX); l14 <= 0 gives 0 */
		if (l14 <= 0) {
			r[i] = 0;
		} else if (ul >= 0) {
			uint32_t p = umul16((uint16_t)ul, (uint16_t)l14) + 8192u; /* < 2**30 */
			uint16_t q = (uint16_t)asr32_16((int32_t)p, 14);           /* < 2**16 */
			r[i] = q > (uint16_t)ADA_R_MAX ? (int16_t)ADA_R_MAX : (int16_t)q;
		} else {
			/* NOT THE HARDWARE: -2**30 < ul l14 < 0, an arithmetic shift of the sum */
			int32_t q = asr32((int32_t)ul * l14 + 8192L, 14);
			r[i] = q < -(int32_t)ADA_R_MAX ? (int16_t)-ADA_R_MAX : (int16_t)q;
		}
		/* u = clamp(u_q4 >> 9, +-ADA_R_MAX): for 0 <= u_q4 < 2**24, u_q4 >> 8 fits 16 bits */
		int32_t uq = in->u_q4[i];
		int16_t u;
		if (uq < 0) {
			/* a signed command (NOT THE HARDWARE); >> is arithmetic (floor) in gcc */
			if (uq < -((int32_t)ADA_R_MAX << ADA_U_SHIFT))
				u = (int16_t)-ADA_R_MAX;
			else
				u = (int16_t)asr32(uq, ADA_U_SHIFT);
		} else if (uq >= ((ADA_R_MAX + 1) << ADA_U_SHIFT)) {
			u = ADA_R_MAX;
		} else {
			u = (int16_t)((uint16_t)sr8(uq) >> (ADA_U_SHIFT - 8u));
		}
		/*
		 * ul moves toward u without overshoot and stays within +-ADA_R_MAX.  Both
		 * >= 0 (every rotor but a reversing one): the difference fits int16 and the
		 * product is 16x16; else it needs 17 bits, |u - ul| LAG < 2**30 in int32.
		 */
		int16_t step; /* |step| <= LAG |u - ul| / 2**16 + 1 <= 9,480 */
		if ((u | ul) >= 0)
			step = sr16((int32_t)(int16_t)(u - ul) * LAG + 32768L);
		else
			step = sr16(((int32_t)u - ul) * LAG + 32768L);
		s->ulag[i] = (int16_t)(ul + step);
		steps[i] = step;
	}
	/* constant indices: the E2 entries fold into adds and shifts (as in model_axis) */
	int32_t dsum = addmul_small(0, e2[N_ROTORS * 3], steps[0]);
	dsum = addmul_small(dsum, e2[N_ROTORS * 3 + 1], steps[1]);
	dsum = addmul_small(dsum, e2[N_ROTORS * 3 + 2], steps[2]);
	dsum = addmul_small(dsum, e2[N_ROTORS * 3 + 3], steps[3]);
	dsum = addmul_small(dsum, e2[N_ROTORS * 3 + 4], steps[4]);
	return addmul_small(dsum, e2[N_ROTORS * 3 + 5], steps[5]);
}

/* step 3: the four rows of the model and their error filters */
static __attribute__((noinline)) void frame_model(const adaptive_inputs_t *in, adaptive_state_t *s, const int16_t r[N_ROTORS], int16_t eh[4])
{
	eh[0] = model_axis(0, r, in->wdot_q8, &s->err_w_q12, 0);
	eh[1] = model_axis(1, r, in->pdot_q8, &s->err_p_q12, 0);
	eh[2] = model_axis(2, r, in->qdot_q8, &s->err_q_q12, 0);
	eh[3] = model_axis(3, r, in->rdot_q8, &s->err_r_q12, s->react);
}

void adaptive_step(const adaptive_inputs_t *in, adaptive_state_t *s, adaptive_outputs_t *out)
{
	uint8_t flags = 0;
	if (!in->armed) {
		adaptive_reset(s);
		for (uint8_t i = 0; i < N_ROTORS; i++)
			out->lam_q14[i] = (int16_t)(LAMBDA_ONE_Q16 >> 2);
		out->rotor = 0;
		out->e_uk = 0;
		out->e_un = 0;
		memcpy(out->mix, s->mix, sizeof(out->mix));
		out->abandoned = 0;
		out->flags = 0;
		return;
	}

	/* 2. r = lambda_hat ulag (RU); the lag then takes this frame's command */
	int16_t r[N_ROTORS];
	int32_t dsum = frame_lag(in, s, r);

	/* 3. model, error, filter (the rdot row with the last frame's reaction) */
	int16_t eh[4];
	frame_model(in, s, r, eh);
	s->react = dsum;

	/* 4., 5. the slot of this frame: 0 h(e), 1 3.41, 2 and 3 a mixer stage each */
	uint8_t slot = (uint8_t)(s->frame & 3u);
	if (slot == 0) {
		int16_t e_uk, e_un;
		s->he_k = project_q10(eh, &e_uk, &e_un);
		s->he_uk = e_uk;
		s->he_un = e_un;
	} else if (slot == 1) {
		if (in->in_air && in->enabled && !in->saturated)
			flags = (uint8_t)(AFLAG_ADAPTED | update_341(s, r));
	} else {
		/* 6. one stage of 3.42 */
		uint8_t stage = (uint8_t)(((s->frame >> 2) << 1) | (slot - 2u));
		if (stage == 0)
			stage_snapshot(s);
		else if (!s->solve_ok)
			;
		else if (stage <= 4)
			stage_pivot(s, (uint8_t)(stage - 1u));
		else if (stage == 5)
			stage_columns(s);
		else {
			stage_rows(s, stage == 6 ? 0 : 3);
			if (stage == 7) {
				uint8_t mask = 0;
				for (uint8_t i = 0; i < N_ROTORS; i++)
					if (s->snap_q14[i] == 0)
						mask |= (uint8_t)(1u << i);
				memcpy(s->mix, s->next, sizeof(s->mix));
				s->abandoned = mask;
				flags |= AFLAG_PUBLISHED;
			}
		}
	}
	uint8_t frame = (uint8_t)(s->frame + 1u);
	if (frame >= MIXER_PERIOD)
		frame = 0;
	s->frame = frame;
	if (!s->solve_ok)
		flags |= AFLAG_SINGULAR;
	if (s->clip)
		flags |= AFLAG_CLIP;

	for (uint8_t i = 0; i < N_ROTORS; i++)
		out->lam_q14[i] = (int16_t)(s->lam_q16[i] >> 2);
	out->rotor = (uint8_t)(s->he_k + 1u);
	out->e_uk = s->he_uk;
	out->e_un = s->he_un;
	memcpy(out->mix, s->mix, sizeof(out->mix));
	out->abandoned = s->abandoned;
	out->flags = flags;
}
