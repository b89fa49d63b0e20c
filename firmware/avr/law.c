/*
 * law.c -- integer state estimation (main-loop step 5) and control law (step 6).
 *
 * Information
 * -----------
 * Line-by-line port of firmware/law/step.py; read that file for the why of
 * each line (frame order, observers, LQR per axis, error saturation,
 * anti-windup, square-speed mixing with attitude priority, setpoint map).
 * This file only adds what C needs to compute the same bits:
 *
 *   * avr-gcc's int is 16 bits, so every sum or difference that the Python
 *     computes on unbounded ints is done here in int32_t, with the first
 *     operand cast (unsigned uint16_t fields above all: uint16 - uint16
 *     would otherwise be computed as unsigned int and wrap);
 *   * mulsr() and every wrap32() of the Python are done in uint32_t, whose
 *     wrap-around is defined, and converted back to int32_t (gcc: modulo
 *     2**32), so even an overflowing product gives the Python's bits;
 *   * >> of a negative value is arithmetic in gcc, as firmware.cint.asr;
 *   * the Python's gain table (step.py _gains, set by set_gains) is law_gains here,
 *     set by law_set_gains with the same integer arithmetic;
 *   * the Python reads the previous frame's values from `st` while it writes
 *     the copy `s`; here the state is updated in place, and every field read
 *     as "previous" is read before the line of the Python that replaces it.
 */
#include "law.h"

#define MODE_OFF ((uint8_t)0)
#define MODE_GROUND ((uint8_t)1)
#define MODE_ATTITUDE ((uint8_t)2)
#define MODE_ALT_HOLD ((uint8_t)3)
#define MODE_POSITION ((uint8_t)4)

#define FLAG_RANGE ((uint8_t)1)
#define FLAG_TOP ((uint8_t)2)
#define FLAG_IDLE ((uint8_t)4)
#define FLAG_ERR_SAT ((uint8_t)8)

#define N_ROTORS 6
#define MIX_COLS 4

static const int16_t sin_table_q14[SIN_TABLE_Q14_LEN] = SIN_TABLE_Q14_INIT;
static const int16_t mixers[MIXERS_LEN] = MIXERS_INIT;

/* The gain table law_step reads (RAM): the designed gains until law_set_gains. */
law_gains_t law_gains = {
#define X(field, designed) designed,
	LAW_GAINS_DESIGNED(X)
#undef X
};

/*
 * k = (K * pct) / 100 for every gain, C's truncating division (step.py gains_for):
 * |K| < 16384 and pct <= 200, so k fits int16_t.  Run when settings are applied (boot,
 * an accepted 's'), never in the 128 Hz frame.  Returns -1 (table unchanged) if a pct
 * is over 200.
 */
int8_t law_set_gains(const uint8_t pct[LAW_GAINS_N])
{
	for (uint8_t i = 0; i < LAW_GAINS_N; i++)
		if (pct[i] > 200u)
			return -1;
	const uint8_t *p = pct;
#define X(field, designed) law_gains.field = (int16_t)(((int32_t)(designed) * *p++) / 100);
	LAW_GAINS_DESIGNED(X)
#undef X
	return 0;
}

/*
 * v >> s (arithmetic), done as whole-byte moves plus at most 7 single-bit
 * steps: with -Os avr-gcc shifts an int32_t by a loop of s 4-byte steps
 * (7 cycles each), which made these shifts about a third of the law's
 * cycles.  (v >> 16) >> n == v >> (16 + n), and v >> 16 fits int16_t, so
 * the rest is a 2-byte shift.  Same bits as firmware.cint.asr.
 */
static inline __attribute__((always_inline)) int32_t asr32(int32_t v, uint8_t s)
{
	if (s >= 16u)
		return (int32_t)(int16_t)((int16_t)(v >> 16) >> (s - 16u));
	if (s >= 8u)
		return (v >> 8) >> (s - 8u);
	return v >> s;
}

/* (int32_t)(((int32_t)x * k + (1L << (s - 1))) >> s), or x * k for s == 0 */
static inline __attribute__((always_inline)) int32_t mulsr(int32_t x, int32_t k, uint8_t s)
{
	uint32_t p = (uint32_t)x * (uint32_t)k;
	if (s == 0)
		return (int32_t)p;
	p += (uint32_t)1 << (s - 1u);
	return asr32((int32_t)p, s);
}

static inline int32_t clamp32(int32_t x, int32_t lo, int32_t hi)
{
	return x < lo ? lo : (x > hi ? hi : x);
}

static inline int16_t sat16(int32_t x)
{
	return (int16_t)clamp32(x, -32768L, 32767L);
}

static inline int32_t min32(int32_t a, int32_t b)
{
	return a < b ? a : b;
}

static inline int32_t wrap_pi_q19(int32_t a)
{
	if (a > PI_Q19)
		a -= TWO_PI_Q19;
	else if (a < -PI_Q19)
		a += TWO_PI_Q19;
	return a;
}

/* Anti-windup rule of the position and altitude integrators (step.py _may_integrate). */
static inline uint8_t may_integrate(int32_t err, int32_t speed, int32_t region, int32_t transit)
{
	if (-region < err && err < region)
		return 1;
	if (err > 0)
		return speed > -(transit >> INT_HOLD_SPEED_SHIFT);
	return speed < (transit >> INT_HOLD_SPEED_SHIFT);
}

static inline int32_t q4_to_mm(int32_t x_q4)
{
	return (x_q4 + 8) >> 4;
}

static inline int32_t q7_to_mm(int32_t x_q7)
{
	return (x_q7 + 64) >> 7;
}

uint16_t law_isqrt32(uint32_t x)
{
	uint32_t root = 0;
	uint32_t bit = (uint32_t)1 << 30;
	while (bit > x)
		bit >>= 2;
	while (bit) {
		if (x >= root + bit) {
			x -= root + bit;
			root = (root >> 1) + bit;
		} else {
			root >>= 1;
		}
		bit >>= 2;
	}
	return (uint16_t)root;
}

int16_t law_sin_q14(int32_t bam)
{
	uint16_t b = (uint16_t)bam;
	uint8_t quadrant = (uint8_t)(b >> 14);
	uint16_t x = (uint16_t)(b & 0x3FFFu);
	if (quadrant & 1u)
		x = (uint16_t)(0x4000u - x);
	uint8_t idx = (uint8_t)(x >> 8);
	int32_t v;
	if (idx >= 64u) {
		v = sin_table_q14[64];
	} else {
		int32_t lo = sin_table_q14[idx];
		v = lo + ((((int32_t)sin_table_q14[idx + 1u] - lo) * (int32_t)(x & 0xFFu) + 128) >> 8);
	}
	return (int16_t)((quadrant & 2u) ? -v : v);
}

static void load_mixer(law_state_t *s, uint8_t k)
{
	const int16_t *m = &mixers[(uint16_t)k * (N_ROTORS * MIX_COLS)];
	s->mix_1_0 = m[0];
	s->mix_1_1 = m[1];
	s->mix_1_2 = m[2];
	s->mix_1_3 = m[3];
	s->mix_2_0 = m[4];
	s->mix_2_1 = m[5];
	s->mix_2_2 = m[6];
	s->mix_2_3 = m[7];
	s->mix_3_0 = m[8];
	s->mix_3_1 = m[9];
	s->mix_3_2 = m[10];
	s->mix_3_3 = m[11];
	s->mix_4_0 = m[12];
	s->mix_4_1 = m[13];
	s->mix_4_2 = m[14];
	s->mix_4_3 = m[15];
	s->mix_5_0 = m[16];
	s->mix_5_1 = m[17];
	s->mix_5_2 = m[18];
	s->mix_5_3 = m[19];
	s->mix_6_0 = m[20];
	s->mix_6_1 = m[21];
	s->mix_6_2 = m[22];
	s->mix_6_3 = m[23];
}

static void read_mixer(const law_state_t *s, int16_t m[N_ROTORS * MIX_COLS])
{
	m[0] = s->mix_1_0;
	m[1] = s->mix_1_1;
	m[2] = s->mix_1_2;
	m[3] = s->mix_1_3;
	m[4] = s->mix_2_0;
	m[5] = s->mix_2_1;
	m[6] = s->mix_2_2;
	m[7] = s->mix_2_3;
	m[8] = s->mix_3_0;
	m[9] = s->mix_3_1;
	m[10] = s->mix_3_2;
	m[11] = s->mix_3_3;
	m[12] = s->mix_4_0;
	m[13] = s->mix_4_1;
	m[14] = s->mix_4_2;
	m[15] = s->mix_4_3;
	m[16] = s->mix_5_0;
	m[17] = s->mix_5_1;
	m[18] = s->mix_5_2;
	m[19] = s->mix_5_3;
	m[20] = s->mix_6_0;
	m[21] = s->mix_6_1;
	m[22] = s->mix_6_2;
	m[23] = s->mix_6_3;
}

int8_t law_reset(law_state_t *state, uint8_t mixer)
{
	if (mixer >= N_MIXERS)
		return -1;
	uint8_t *p = (uint8_t *)state;
	for (uint16_t i = 0; i < sizeof(*state); i++)
		p[i] = 0;
	load_mixer(state, mixer);
	return 0;
}

/* Roll / pitch Kalman step (firmware.law.step._rate_observer). */
static void rate_observer(int16_t *acc, int16_t *rate, int16_t cmd, int16_t meas)
{
	int32_t a = *acc;
	int32_t r = *rate;
	int32_t acc_bar = a + mulsr((int32_t)cmd - a, OBS_LAG, OBS_LAG_SHIFT);
	int32_t rate_bar = r + mulsr(a, OBS_A21, OBS_A21_SHIFT) + mulsr(cmd, OBS_B2, OBS_B2_SHIFT);
	int32_t innov = sat16((int32_t)meas - rate_bar);
	*acc = sat16(acc_bar + mulsr(innov, OBS_M_ACC, OBS_M_ACC_SHIFT));
	*rate = sat16(rate_bar + mulsr(innov, OBS_M_RATE, OBS_M_RATE_SHIFT));
}

/* Yaw Kalman step (firmware.law.step._yaw_observer): acc is the rotor-torque part of rdot. */
static void yaw_observer(int16_t *acc, int16_t *rate, int16_t cmd, int16_t meas)
{
	int32_t a = *acc;
	int32_t r = *rate;
	int32_t acc_bar = a + mulsr((int32_t)cmd - a, OBS_YAW_LAG, OBS_YAW_LAG_SHIFT);
	int32_t rate_bar =
		r + mulsr(a, OBS_YAW_A21, OBS_YAW_A21_SHIFT) + mulsr(cmd, OBS_YAW_B2, OBS_YAW_B2_SHIFT);
	int32_t innov = sat16((int32_t)meas - rate_bar);
	*acc = sat16(acc_bar + mulsr(innov, OBS_YAW_M_ACC, OBS_YAW_M_ACC_SHIFT));
	*rate = sat16(rate_bar + mulsr(innov, OBS_YAW_M_RATE, OBS_YAW_M_RATE_SHIFT));
}

void law_step(const law_inputs_t *in, law_state_t *s, law_outputs_t *out)
{
	uint8_t flags = 0;

	/* -------------------------------------------------- 1. mode, mixer hook */
	uint8_t running = in->motors_running != 0;
	uint8_t airborne = running && in->in_air != 0;
	uint8_t pos_ok = in->pos_valid != 0;
	uint8_t mode;
	if (!running)
		mode = MODE_OFF;
	else if (!airborne)
		mode = MODE_GROUND;
	else if (pos_ok)
		mode = MODE_POSITION;
	else if (in->alt_hold != 0)
		mode = MODE_ALT_HOLD;
	else
		mode = MODE_ATTITUDE;
	uint8_t sel = in->mixer_select;
	if (sel >= 1u && sel <= N_MIXERS)
		load_mixer(s, (uint8_t)(sel - 1u));

	/* -------------------------------------------------- 2. attitude */
	int16_t gp = sat16(mulsr(in->gyro_roll, GYRO_TO_RATE_Q12, GYRO_TO_RATE_Q12_SHIFT));
	int16_t gq = sat16(mulsr(in->gyro_pitch, GYRO_TO_RATE_Q12, GYRO_TO_RATE_Q12_SHIFT));
	int16_t gr = sat16(mulsr(in->gyro_yaw, GYRO_TO_RATE_Q12, GYRO_TO_RATE_Q12_SHIFT));
	int32_t acc_phi = sat16(-mulsr(in->acc_y, ACC_TO_ANGLE_Q12, ACC_TO_ANGLE_Q12_SHIFT));
	int32_t acc_theta = sat16(mulsr(in->acc_x, ACC_TO_ANGLE_Q12, ACC_TO_ANGLE_Q12_SHIFT));
	int32_t k_acc;
	uint8_t k_acc_s;
	if (airborne) {
		k_acc = ACC_GAIN_AIR;
		k_acc_s = ACC_GAIN_AIR_SHIFT;
	} else {
		k_acc = ACC_GAIN_GROUND;
		k_acc_s = ACC_GAIN_GROUND_SHIFT;
	}
	int32_t phi = s->phi_q19 + gp;
	phi += mulsr(sat16(acc_phi - (phi >> 7)), k_acc, k_acc_s);
	int32_t theta = s->theta_q19 + gq;
	theta += mulsr(sat16(acc_theta - (theta >> 7)), k_acc, k_acc_s);
	if (airborne) {
		phi -= mulsr(phi >> 7, WASHOUT_GAIN, WASHOUT_GAIN_SHIFT);
		theta -= mulsr(theta >> 7, WASHOUT_GAIN, WASHOUT_GAIN_SHIFT);
	}
	phi = clamp32(phi, -PI_Q19, PI_Q19);
	theta = clamp32(theta, -PI_Q19, PI_Q19);
	int32_t psi = wrap_pi_q19(s->psi_q19 + gr);
	s->phi_q19 = phi;
	s->theta_q19 = theta;
	s->psi_q19 = psi;
	int32_t phi12 = phi >> 7;
	int32_t theta12 = theta >> 7;
	int32_t psi12 = psi >> 7;

	/* -------------------------------------------------- 3. observers */
	/* s->cmd_* still hold the previous frame's commands (written at the end) */
	rate_observer(&s->pdot_q8, &s->p_q12, s->cmd_pdot_q8, gp);
	rate_observer(&s->qdot_q8, &s->q_q12, s->cmd_qdot_q8, gq);
	yaw_observer(&s->rdot_q8, &s->r_q12, s->cmd_rdot_q8, gr);

	uint8_t src = pos_ok ? 1u : 0u;
	uint8_t prev_pos_src = s->pos_src;
	int32_t z_meas;
	int32_t m_w, m_z, m_b;
	uint8_t m_w_s, m_z_s, m_b_s;
	if (pos_ok) {
		z_meas = clamp32(in->pos_d_mm, -POS_IN_MAX_MM, POS_IN_MAX_MM);
		m_w = ALT_M_W_POS;
		m_w_s = ALT_M_W_POS_SHIFT;
		m_z = ALT_M_Z_POS;
		m_z_s = ALT_M_Z_POS_SHIFT;
		m_b = ALT_M_B_POS;
		m_b_s = ALT_M_B_POS_SHIFT;
	} else {
		z_meas = -mulsr((int32_t)in->pressure_ground - (int32_t)in->pressure, BARO_TO_MM,
				BARO_TO_MM_SHIFT);
		m_w = ALT_M_W_BARO;
		m_w_s = ALT_M_W_BARO_SHIFT;
		m_z = ALT_M_Z_BARO;
		m_z_s = ALT_M_Z_BARO_SHIFT;
		m_b = ALT_M_B_BARO;
		m_b_s = ALT_M_B_BARO_SHIFT;
	}
	if (src != prev_pos_src)
		s->z_q7 = z_meas * 128L;
	int32_t w_bar, z_bar;
	if (airborne) {
		int32_t acc_z = (int32_t)G_Q8 + s->cmd_az_q8 + ((s->abias_q16 + 128) >> 8);
		w_bar = s->w_q4 + mulsr(acc_z, ALT_A_TO_W, ALT_A_TO_W_SHIFT);
		z_bar = s->z_q7 + q4_to_mm(s->w_q4) + mulsr(acc_z, ALT_A_TO_Z, ALT_A_TO_Z_SHIFT);
	} else {
		w_bar = 0;
		z_bar = s->z_q7;
	}
	int32_t innov = sat16(z_meas - q7_to_mm(z_bar));
	s->w_q4 = clamp32(w_bar + mulsr(innov, m_w, m_w_s), -VEL_Q4_MAX, VEL_Q4_MAX);
	int32_t w_mm_s = q4_to_mm(s->w_q4);
	s->z_q7 = z_bar + mulsr(innov, m_z, m_z_s);
	if (airborne)
		s->abias_q16 = clamp32(s->abias_q16 + mulsr(innov, m_b, m_b_s), -ABIAS_MAX_Q16,
				       ABIAS_MAX_Q16);

	int32_t bam = mulsr(psi12, PSI_TO_BAM16, PSI_TO_BAM16_SHIFT);
	int32_t sin_psi = law_sin_q14(bam);
	int32_t cos_psi = law_sin_q14(bam + 0x4000L);
	if (pos_ok) {
		int32_t pn = clamp32(in->pos_n_mm, -POS_IN_MAX_MM, POS_IN_MAX_MM);
		int32_t pe = clamp32(in->pos_e_mm, -POS_IN_MAX_MM, POS_IN_MAX_MM);
		if (prev_pos_src == 0) {
			s->xn_q7 = pn * 128L;
			s->xe_q7 = pe * 128L;
			s->vn_q4 = 0;
			s->ve_q4 = 0;
		} else {
			int32_t vn_bar, ve_bar, xn_bar, xe_bar;
			if (airborne) {
				int32_t a_fwd = -mulsr(theta12, TILT_TO_ACC_Q8, TILT_TO_ACC_Q8_SHIFT);
				int32_t a_right = mulsr(phi12, TILT_TO_ACC_Q8, TILT_TO_ACC_Q8_SHIFT);
				int32_t a_n = mulsr(a_fwd, cos_psi, 14) - mulsr(a_right, sin_psi, 14);
				int32_t a_e = mulsr(a_fwd, sin_psi, 14) + mulsr(a_right, cos_psi, 14);
				a_n += (s->bn_q16 + 128) >> 8;
				a_e += (s->be_q16 + 128) >> 8;
				vn_bar = s->vn_q4 + mulsr(a_n, POS_A_TO_V, POS_A_TO_V_SHIFT);
				ve_bar = s->ve_q4 + mulsr(a_e, POS_A_TO_V, POS_A_TO_V_SHIFT);
				xn_bar = s->xn_q7 + q4_to_mm(s->vn_q4) +
					 mulsr(a_n, POS_A_TO_X, POS_A_TO_X_SHIFT);
				xe_bar = s->xe_q7 + q4_to_mm(s->ve_q4) +
					 mulsr(a_e, POS_A_TO_X, POS_A_TO_X_SHIFT);
			} else {
				vn_bar = 0;
				ve_bar = 0;
				xn_bar = s->xn_q7;
				xe_bar = s->xe_q7;
			}
			int32_t innov_n = sat16(pn - q7_to_mm(xn_bar));
			int32_t innov_e = sat16(pe - q7_to_mm(xe_bar));
			vn_bar += mulsr(innov_n, POS_M_V, POS_M_V_SHIFT);
			ve_bar += mulsr(innov_e, POS_M_V, POS_M_V_SHIFT);
			s->vn_q4 = clamp32(vn_bar, -VEL_Q4_MAX, VEL_Q4_MAX);
			s->ve_q4 = clamp32(ve_bar, -VEL_Q4_MAX, VEL_Q4_MAX);
			s->xn_q7 = xn_bar + mulsr(innov_n, POS_M_X, POS_M_X_SHIFT);
			s->xe_q7 = xe_bar + mulsr(innov_e, POS_M_X, POS_M_X_SHIFT);
			if (airborne) {
				s->bn_q16 = clamp32(s->bn_q16 + mulsr(innov_n, POS_M_B, POS_M_B_SHIFT),
						    -POS_BIAS_MAX_Q16, POS_BIAS_MAX_Q16);
				s->be_q16 = clamp32(s->be_q16 + mulsr(innov_e, POS_M_B, POS_M_B_SHIFT),
						    -POS_BIAS_MAX_Q16, POS_BIAS_MAX_Q16);
			}
		}
	} else {
		s->vn_q4 = 0;
		s->ve_q4 = 0;
	}
	s->pos_src = src;
	int32_t vn_mm_s = q4_to_mm(s->vn_q4);
	int32_t ve_mm_s = q4_to_mm(s->ve_q4);

	/* -------------------------------------------------- 4. control */
	int32_t stick_roll = clamp32(in->stick_roll, -STICK_FULL, STICK_FULL);
	int32_t stick_pitch = clamp32(in->stick_pitch, -STICK_FULL, STICK_FULL);
	int32_t stick_yaw = clamp32(in->stick_yaw, -STICK_FULL, STICK_FULL);
	int32_t throttle = clamp32(in->stick_throttle, 0, STICK_FULL);
	int32_t phi_cmd = mulsr(stick_roll, STICK_TO_ANGLE_Q12, STICK_TO_ANGLE_Q12_SHIFT);
	int32_t theta_cmd = mulsr(stick_pitch, STICK_TO_ANGLE_Q12, STICK_TO_ANGLE_Q12_SHIFT);
	int32_t r_cmd = mulsr(stick_yaw, STICK_TO_YAW_RATE_Q12, STICK_TO_YAW_RATE_Q12_SHIFT);
	if (!airborne)
		r_cmd = 0; /* on the ground the yaw stick arms / disarms, it does not yaw */

	/* heading */
	if (airborne)
		s->psi_ref_q19 = wrap_pi_q19(s->psi_ref_q19 + r_cmd);
	else
		s->psi_ref_q19 = psi;
	int32_t e_psi = wrap_pi_q19(psi - s->psi_ref_q19) >> 7;
	if (e_psi > YAW_ERR_MAX_Q12 || e_psi < -YAW_ERR_MAX_Q12) {
		e_psi = clamp32(e_psi, -YAW_ERR_MAX_Q12, YAW_ERR_MAX_Q12);
		flags |= FLAG_ERR_SAT;
	}
	if (!airborne)
		s->int_yaw_q19 = 0;
	else if (-INT_REGION_YAW_Q12 < e_psi && e_psi < INT_REGION_YAW_Q12)
		s->int_yaw_q19 = clamp32(s->int_yaw_q19 + e_psi, -INT_MAX_YAW_Q19, INT_MAX_YAW_Q19);
	int32_t u = mulsr(s->rdot_q8, law_gains.k_yaw_acc, K_YAW_ACC_SHIFT) +
		    mulsr(sat16((int32_t)s->r_q12 - r_cmd), law_gains.k_yaw_rate, K_YAW_RATE_SHIFT) +
		    mulsr(e_psi, law_gains.k_yaw_angle, K_YAW_ANGLE_SHIFT) +
		    mulsr(s->int_yaw_q19 >> 7, law_gains.k_yaw_int, K_YAW_INT_SHIFT);
	int32_t cmd_r = clamp32(-u, -CMD_MAX_YAW_Q8, CMD_MAX_YAW_Q8);

	int32_t u_p, u_q;
	if (mode == MODE_POSITION) {
		int32_t speed = in->transit_xy_mm_s == 0 ? (int32_t)TRANSIT_XY_DEFAULT_MM_S
							 : (int32_t)in->transit_xy_mm_s;
		speed = min32(speed, 0x7FFF);
		int32_t elim = min32(mulsr(speed, TRANSIT_XY_TO_ELIM, TRANSIT_XY_TO_ELIM_SHIFT),
				     POS_ERR_MAX_MM);
		int32_t tn = clamp32(in->target_n_mm, -POS_IN_MAX_MM, POS_IN_MAX_MM);
		int32_t te = clamp32(in->target_e_mm, -POS_IN_MAX_MM, POS_IN_MAX_MM);
		int32_t raw_n = q7_to_mm(s->xn_q7) - tn;
		int32_t raw_e = q7_to_mm(s->xe_q7) - te;
		int32_t e_n = clamp32(raw_n, -elim, elim);
		int32_t e_e = clamp32(raw_e, -elim, elim);
		if (e_n != raw_n || e_e != raw_e)
			flags |= FLAG_ERR_SAT;
		if (may_integrate(e_n, vn_mm_s, INT_REGION_POS_MM, speed))
			s->int_n_q7 = clamp32(s->int_n_q7 + e_n, -INT_MAX_POS_Q7, INT_MAX_POS_Q7);
		if (may_integrate(e_e, ve_mm_s, INT_REGION_POS_MM, speed))
			s->int_e_q7 = clamp32(s->int_e_q7 + e_e, -INT_MAX_POS_Q7, INT_MAX_POS_Q7);
		int32_t i_n = s->int_n_q7 >> 7;
		int32_t i_e = s->int_e_q7 >> 7;
		/* earth (north, east) -> heading frame (forward, right) */
		int32_t e_f = mulsr(e_n, cos_psi, 14) + mulsr(e_e, sin_psi, 14);
		int32_t e_r = mulsr(e_e, cos_psi, 14) - mulsr(e_n, sin_psi, 14);
		int32_t v_f = mulsr(vn_mm_s, cos_psi, 14) + mulsr(ve_mm_s, sin_psi, 14);
		int32_t v_r = mulsr(ve_mm_s, cos_psi, 14) - mulsr(vn_mm_s, sin_psi, 14);
		int32_t i_f = mulsr(i_n, cos_psi, 14) + mulsr(i_e, sin_psi, 14);
		int32_t i_r = mulsr(i_e, cos_psi, 14) - mulsr(i_n, sin_psi, 14);
		/* disturbance feedforward: the tilt that cancels the observers' acceleration bias
		 * (BIAS_FEEDFORWARD is a compile-time constant: the other branch is not built) */
		int32_t theta_ff = 0;
		int32_t phi_ff = 0;
		if (BIAS_FEEDFORWARD) {
			int32_t b_n = (s->bn_q16 + 128) >> 8;
			int32_t b_e = (s->be_q16 + 128) >> 8;
			int32_t b_f = mulsr(b_n, cos_psi, 14) + mulsr(b_e, sin_psi, 14);
			int32_t b_r = mulsr(b_e, cos_psi, 14) - mulsr(b_n, sin_psi, 14);
			theta_ff = mulsr(b_f, ACC_TO_TILT_Q12, ACC_TO_TILT_Q12_SHIFT);
			phi_ff = -mulsr(b_r, ACC_TO_TILT_Q12, ACC_TO_TILT_Q12_SHIFT);
		}
		u_q = mulsr(s->qdot_q8, law_gains.k_north_acc, K_NORTH_ACC_SHIFT) +
		      mulsr(s->q_q12, law_gains.k_north_rate, K_NORTH_RATE_SHIFT) +
		      mulsr(theta12 - theta_ff, law_gains.k_north_angle, K_NORTH_ANGLE_SHIFT) +
		      mulsr(v_f, law_gains.k_north_vel, K_NORTH_VEL_SHIFT) +
		      mulsr(e_f, law_gains.k_north_pos, K_NORTH_POS_SHIFT) +
		      mulsr(i_f, law_gains.k_north_int, K_NORTH_INT_SHIFT);
		u_p = mulsr(s->pdot_q8, law_gains.k_east_acc, K_EAST_ACC_SHIFT) +
		      mulsr(s->p_q12, law_gains.k_east_rate, K_EAST_RATE_SHIFT) +
		      mulsr(phi12 - phi_ff, law_gains.k_east_angle, K_EAST_ANGLE_SHIFT) +
		      mulsr(v_r, law_gains.k_east_vel, K_EAST_VEL_SHIFT) +
		      mulsr(e_r, law_gains.k_east_pos, K_EAST_POS_SHIFT) +
		      mulsr(i_r, law_gains.k_east_int, K_EAST_INT_SHIFT);
	} else {
		s->int_n_q7 = 0;
		s->int_e_q7 = 0;
		int32_t raw_p = phi12 - phi_cmd;
		int32_t raw_q = theta12 - theta_cmd;
		int32_t e_phi = clamp32(raw_p, -ANGLE_ERR_MAX_Q12, ANGLE_ERR_MAX_Q12);
		int32_t e_theta = clamp32(raw_q, -ANGLE_ERR_MAX_Q12, ANGLE_ERR_MAX_Q12);
		if (e_phi != raw_p || e_theta != raw_q)
			flags |= FLAG_ERR_SAT;
		if (!airborne) {
			s->int_roll_q19 = 0;
			s->int_pitch_q19 = 0;
		} else {
			if (-INT_REGION_ANGLE_Q12 < e_phi && e_phi < INT_REGION_ANGLE_Q12)
				s->int_roll_q19 = clamp32(s->int_roll_q19 + e_phi, -INT_MAX_ROLL_Q19,
							  INT_MAX_ROLL_Q19);
			if (-INT_REGION_ANGLE_Q12 < e_theta && e_theta < INT_REGION_ANGLE_Q12)
				s->int_pitch_q19 = clamp32(s->int_pitch_q19 + e_theta,
							   -INT_MAX_PITCH_Q19, INT_MAX_PITCH_Q19);
		}
		u_p = mulsr(s->pdot_q8, law_gains.k_roll_acc, K_ROLL_ACC_SHIFT) +
		      mulsr(s->p_q12, law_gains.k_roll_rate, K_ROLL_RATE_SHIFT) +
		      mulsr(e_phi, law_gains.k_roll_angle, K_ROLL_ANGLE_SHIFT) +
		      mulsr(s->int_roll_q19 >> 7, law_gains.k_roll_int, K_ROLL_INT_SHIFT);
		u_q = mulsr(s->qdot_q8, law_gains.k_pitch_acc, K_PITCH_ACC_SHIFT) +
		      mulsr(s->q_q12, law_gains.k_pitch_rate, K_PITCH_RATE_SHIFT) +
		      mulsr(e_theta, law_gains.k_pitch_angle, K_PITCH_ANGLE_SHIFT) +
		      mulsr(s->int_pitch_q19 >> 7, law_gains.k_pitch_int, K_PITCH_INT_SHIFT);
	}
	int32_t cmd_p = clamp32(-u_p, -CMD_MAX_RP_Q8, CMD_MAX_RP_Q8);
	int32_t cmd_q = clamp32(-u_q, -CMD_MAX_RP_Q8, CMD_MAX_RP_Q8);

	/* altitude / collective */
	int32_t az;
	if (mode == MODE_POSITION || mode == MODE_ALT_HOLD) {
		if (mode == MODE_POSITION) {
			s->z_ref_q7 = clamp32(in->target_d_mm, -POS_IN_MAX_MM, POS_IN_MAX_MM) * 128L;
		} else {
			if (s->mode != MODE_ALT_HOLD) /* s->mode: the previous frame's */
				s->z_ref_q7 = s->z_q7;
			int32_t dev = throttle - THROTTLE_MID;
			if (dev > THROTTLE_DEADBAND)
				s->z_ref_q7 -= mulsr(dev - THROTTLE_DEADBAND, THROTTLE_TO_CLIMB_MM_S,
						     THROTTLE_TO_CLIMB_MM_S_SHIFT);
			else if (dev < -THROTTLE_DEADBAND)
				s->z_ref_q7 -= mulsr(dev + THROTTLE_DEADBAND, THROTTLE_TO_CLIMB_MM_S,
						     THROTTLE_TO_CLIMB_MM_S_SHIFT);
		}
		int32_t zspeed = in->transit_z_mm_s == 0 ? (int32_t)TRANSIT_Z_DEFAULT_MM_S
							 : (int32_t)in->transit_z_mm_s;
		zspeed = min32(zspeed, 0x7FFF);
		int32_t zlim = min32(mulsr(zspeed, TRANSIT_Z_TO_ELIM, TRANSIT_Z_TO_ELIM_SHIFT),
				     Z_ERR_MAX_MM);
		int32_t raw_z = q7_to_mm(s->z_q7) - q7_to_mm(s->z_ref_q7);
		int32_t e_z = clamp32(raw_z, -zlim, zlim);
		if (e_z != raw_z)
			flags |= FLAG_ERR_SAT;
		if (may_integrate(e_z, w_mm_s, INT_REGION_Z_MM, zspeed))
			s->int_z_q7 = clamp32(s->int_z_q7 + e_z, -INT_MAX_Z_Q7, INT_MAX_Z_Q7);
		int32_t u_z = mulsr(w_mm_s, law_gains.k_alt_vel, K_ALT_VEL_SHIFT) +
			      mulsr(e_z, law_gains.k_alt_pos, K_ALT_POS_SHIFT) +
			      mulsr(s->int_z_q7 >> 7, law_gains.k_alt_int, K_ALT_INT_SHIFT);
		az = -(int32_t)G_Q8 - u_z;
		if (BIAS_FEEDFORWARD)
			az -= (s->abias_q16 + 128) >> 8; /* bias feedforward */
		if (TILT_COMPENSATION) {
			int32_t tilt2 =
			    min32((phi12 * phi12 + theta12 * theta12) >> 12, TILT2_MAX_Q12);
			az += mulsr(az, tilt2 >> 1, 12);
		}
	} else {
		s->int_z_q7 = 0;
		s->z_ref_q7 = s->z_q7;
		az = -mulsr(throttle, THROTTLE_TO_AZ_Q8, THROTTLE_TO_AZ_Q8_SHIFT);
	}
	int32_t cmd_az = clamp32(az, AZ_MIN_Q8, 0);

	if (mode == MODE_OFF) {
		cmd_az = 0;
		cmd_p = 0;
		cmd_q = 0;
		cmd_r = 0;
		s->int_roll_q19 = 0;
		s->int_pitch_q19 = 0;
	}

	/* -------------------------------------------------- 5. mixer and setpoints */
	uint8_t setpoints[N_ROTORS] = {0, 0, 0, 0, 0, 0};
	int32_t w2_out[N_ROTORS] = {0, 0, 0, 0, 0, 0};
	if (mode != MODE_OFF) {
		int16_t mix[N_ROTORS * MIX_COLS];
		int32_t wsq[N_ROTORS] = {0, 0, 0, 0, 0, 0};
		uint8_t active[N_ROTORS] = {0, 0, 0, 0, 0, 0};
		int32_t hi = -0x7FFFFFFFL;
		int32_t lo = 0x7FFFFFFFL;
		read_mixer(s, mix);
		for (uint8_t i = 0; i < N_ROTORS; i++) {
			const int16_t *m = &mix[MIX_COLS * i];
			if (m[0] == 0 && m[1] == 0 && m[2] == 0 && m[3] == 0)
				continue;
			active[i] = 1;
			int32_t v = (int32_t)((uint32_t)mulsr(cmd_az, m[0], MIX_SHIFT_0) +
					      (uint32_t)mulsr(cmd_p, m[1], MIX_SHIFT_1) +
					      (uint32_t)mulsr(cmd_q, m[2], MIX_SHIFT_2) +
					      (uint32_t)mulsr(cmd_r, m[3], MIX_SHIFT_3));
			wsq[i] = v;
			if (v > hi)
				hi = v;
			if (v < lo)
				lo = v;
		}
		int32_t shift = 0;
		if (hi >= lo) {
			if ((uint32_t)hi - (uint32_t)lo > (uint32_t)(WSQ_MAX_Q4 - WSQ_IDLE_Q4)) {
				/* (hi + lo) >> 1 without the int32 overflow of hi + lo */
				int32_t mid = (hi >> 1) + (lo >> 1) + (hi & lo & 1);
				shift = ((WSQ_MAX_Q4 + WSQ_IDLE_Q4) >> 1) - mid;
				flags |= FLAG_RANGE;
			} else if (hi > WSQ_MAX_Q4) {
				shift = WSQ_MAX_Q4 - hi;
			} else if (lo < WSQ_IDLE_Q4) {
				shift = WSQ_IDLE_Q4 - lo;
			}
		}
		/* battery compensation factor V0 / V, Q14: 1 - x + x^2, x = (V - V0) / V0 */
		int32_t batt_q14;
		if (in->battery_mv == 0) {
			batt_q14 = 1L << 14;
		} else {
			int32_t vb = clamp32(in->battery_mv, BATT_MIN_MV, BATT_MAX_MV);
			int32_t x = mulsr(vb - BATT_NOMINAL_MV, BATT_DV_TO_Q15, BATT_DV_TO_Q15_SHIFT);
			batt_q14 = (1L << 14) - (x >> 1) + mulsr(x, x, 16);
		}
		for (uint8_t i = 0; i < N_ROTORS; i++) {
			int32_t w2 = WSQ_IDLE_Q4;
			if (active[i]) {
				w2 = wsq[i] + shift;
				if (w2 >= WSQ_MAX_Q4) {
					w2 = WSQ_MAX_Q4;
					flags |= FLAG_TOP;
				} else if (w2 <= WSQ_IDLE_Q4) {
					w2 = WSQ_IDLE_Q4;
					flags |= FLAG_IDLE;
				}
			}
			w2_out[i] = w2;
			int32_t omega_q2 = law_isqrt32((uint32_t)w2);
			int32_t mv = mulsr(omega_q2, SP_KE_MV, SP_KE_MV_SHIFT) +
				     mulsr(w2 >> SP_WSQ_SHIFT, SP_KR_MV, SP_KR_MV_SHIFT) + SP_I0_MV;
			int32_t sp_q4 = mulsr(mv, SP_PER_MV_Q4, SP_PER_MV_Q4_SHIFT);
			int32_t sp = (mulsr(sp_q4, batt_q14, 14) + 8) >> 4;
			if (sp >= SP_MAX) {
				sp = SP_MAX;
				flags |= FLAG_TOP;
			} else if (sp < SP_MIN_RUNNING) {
				sp = SP_MIN_RUNNING;
			}
			setpoints[i] = (uint8_t)sp;
		}
	}

	s->cmd_az_q8 = (int16_t)cmd_az;
	s->cmd_pdot_q8 = (int16_t)cmd_p;
	s->cmd_qdot_q8 = (int16_t)cmd_q;
	s->cmd_rdot_q8 = (int16_t)cmd_r;
	s->mode = mode;

	out->motor1 = setpoints[0];
	out->motor2 = setpoints[1];
	out->motor3 = setpoints[2];
	out->motor4 = setpoints[3];
	out->motor5 = setpoints[4];
	out->motor6 = setpoints[5];
	out->phi_q12 = (int16_t)phi12;
	out->theta_q12 = (int16_t)theta12;
	out->psi_q12 = (int16_t)psi12;
	out->p_q12 = s->p_q12;
	out->q_q12 = s->q_q12;
	out->r_q12 = s->r_q12;
	out->pdot_q8 = s->pdot_q8;
	out->qdot_q8 = s->qdot_q8;
	out->rdot_q8 = s->rdot_q8;
	out->alt_mm = sat16(-q7_to_mm(s->z_q7));
	out->climb_mm_s = sat16(-w_mm_s);
	out->vel_n_mm_s = (int16_t)vn_mm_s;
	out->vel_e_mm_s = (int16_t)ve_mm_s;
	out->cmd_az_q8 = (int16_t)cmd_az;
	out->cmd_pdot_q8 = (int16_t)cmd_p;
	out->cmd_qdot_q8 = (int16_t)cmd_q;
	out->cmd_rdot_q8 = (int16_t)cmd_r;
	out->int_roll = sat16(s->int_roll_q19 >> 7);
	out->int_pitch = sat16(s->int_pitch_q19 >> 7);
	out->int_yaw = sat16(s->int_yaw_q19 >> 7);
	out->int_z = sat16(s->int_z_q7 >> 7);
	out->mode = mode;
	out->flags = flags;
	out->w2_q4_1 = w2_out[0];
	out->w2_q4_2 = w2_out[1];
	out->w2_q4_3 = w2_out[2];
	out->w2_q4_4 = w2_out[3];
	out->w2_q4_5 = w2_out[4];
	out->w2_q4_6 = w2_out[5];
}
