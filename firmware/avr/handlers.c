/*
 * handlers.c -- C twins of the firmware's interrupt handlers and of main-loop
 * steps 2, 3, 4 and 7, timed on simavr (see handlers.h).
 *
 * Each function follows its Python original line by line:
 *   TIMER2_COMPA  firmware/timing.py   Timing.isr_tick
 *   ADC           firmware/adc.py      Adc.isr_complete
 *   USART0_RX     firmware/uart.py     Uart.isr_rx
 *   USART0_UDRE   firmware/uart.py     Uart.isr_udre
 *   USART1_RX     firmware/rc.py       Rc.isr_serial_rx
 *   TIMER1_CAPT   firmware/rc.py       Rc.isr_ppm_capture
 *   TWI           firmware/motors.py   Motors.isr_twi
 *   TIMER3_COMPA  firmware/main.py     Firmware.isr_128hz (+ indicators.update)
 *   step 2        firmware/rc.py       Rc.process
 *   step 3        firmware/main.py     main_program step 3 (Adc.scaled_sums, neutrals, battery)
 *   step 4        firmware/modes.py    Modes.step, Modes.vision_step (+ the rest of step 4 in main.py)
 *   step 7        firmware/main.py     Firmware._twi_step (+ Motors.start_setpoints)
 *   load permille firmware/main.py     main_program, start of the loop
 *   accounting    firmware/main.py     main_program, end of the loop
 * Integer types are the Python docstrings' (uint16_t counters, ...). Every
 * handler adds its declared cost to hx_isr_cycles as the Python does; the
 * value added here is a placeholder (HX_COST). avr-gcc chooses the add's
 * instructions by the constant's bytes (adiw + adc below 64, one subi fewer
 * for a zero low byte), but every cost the handlers charge takes the
 * placeholder's 20 cycles (tests/test_equiv_costs.py compiles each and counts).
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <stdint.h>
#include <string.h>

#include "handlers.h"

#define HX_COST ((uint32_t)100)

volatile uint8_t hx_reg_UDR0, hx_reg_UCSR0B, hx_reg_UCSR1A, hx_reg_UDR1;
volatile uint8_t hx_reg_TWSR, hx_reg_TWDR, hx_reg_TWCR, hx_reg_ADMUX;
volatile uint16_t hx_reg_ADC, hx_reg_OCR1B, hx_reg_ICR1, hx_reg_TCNT1, hx_reg_TCNT3;

/* ---- timing (TIMER2_COMPA, 10 kHz) ------------------------------------- */

#define TICKS_PER_MS 10u

static uint8_t t2_ticks;
static volatile uint16_t ms;
static volatile uint32_t isr_cycles;

void __vector_hx_timer2(void)
{
	uint8_t t = (uint8_t)(t2_ticks + 1u);
	if (t >= TICKS_PER_MS) {
		t2_ticks = 0;
		ms++;
		isr_cycles += HX_COST;
		return;
	}
	t2_ticks = t;
	isr_cycles += HX_COST;
}

/* ---- ADC ---------------------------------------------------------------- */

#define N_ADC 8u
#define SAMPLES_PER_REFRESH 80u
#define ADC_TRIGGER_TICKS 244u

/* channel -> ring (board.py: yaw 0, roll 1, pitch 2, pressure 3, battery 4,
 * acc z 5, acc y 6, acc x 7; rings of 12 for 0,1,2,3,6,7 and of 4 for 4,5) */
static const uint8_t ring_size[N_ADC] = {12, 12, 12, 12, 4, 4, 12, 12};
static const uint8_t ring_off[N_ADC] = {0, 12, 24, 36, 48, 52, 56, 68};
static uint16_t ring[80];
static uint8_t ring_pos[N_ADC];
static volatile uint16_t adc_sums[N_ADC];
/* adc.py SCHEDULE: 4 blocks of (6 high, acc z, 6 high, battery, 6 high),
 * high = roll, pitch, yaw, acc x, acc y, pressure */
#define HI6 1, 2, 0, 7, 6, 3
static const uint8_t schedule[SAMPLES_PER_REFRESH] = {
	HI6, 5, HI6, 4, HI6, HI6, 5, HI6, 4, HI6,
	HI6, 5, HI6, 4, HI6, HI6, 5, HI6, 4, HI6,
};
static uint8_t sched_pos;
static volatile uint8_t adc_refreshes;
static volatile uint16_t adc_samples, adc_missed;
static uint16_t adc_trigger;

void __vector_hx_adc(void)
{
	uint16_t value = HX_REG(ADC);
	uint8_t pos = sched_pos;
	uint8_t ch = schedule[pos];
	uint8_t rp = ring_pos[ch];
	uint16_t *slot = &ring[ring_off[ch] + rp];
	adc_sums[ch] = (uint16_t)(adc_sums[ch] - *slot + value);
	*slot = value;
	rp++;
	ring_pos[ch] = rp >= ring_size[ch] ? 0 : rp;
	pos++;
	if (pos >= SAMPLES_PER_REFRESH) {
		pos = 0;
		adc_refreshes++;
	}
	sched_pos = pos;
	adc_samples++;
	HX_REG(ADMUX) = schedule[pos];
	uint16_t trigger = (uint16_t)(adc_trigger + ADC_TRIGGER_TICKS);
	uint16_t now = HX_REG(TCNT1);
	while ((uint16_t)(now - trigger) < 0x8000u) { /* this trigger has passed: next slot */
		trigger = (uint16_t)(trigger + ADC_TRIGGER_TICKS);
		adc_missed++;
	}
	adc_trigger = trigger;
	HX_REG(OCR1B) = trigger;
	TIFR1 = _BV(OCF1B);
	isr_cycles += HX_COST;
}

/* ---- USART0 receive ----------------------------------------------------- */

#define RX_FRAME_MAX 96u
#define MK_START 0x23u
#define MK_END 0x0Du

static uint8_t rx_ring[256]; /* RX_RING_SIZE: a uint8_t index wraps by itself */
static uint8_t rx_head, rx_frame_start, rx_frame_len, rx_in_frame;
static volatile uint8_t rx_committed, rx_tail;
static volatile uint16_t rx_frames, rx_garbage, rx_truncated, rx_overlong, rx_overflow;

void __vector_hx_usart0_rx(void)
{
	uint8_t b = HX_REG(UDR0);
	if (b == MK_START) {
		if (rx_in_frame) {
			rx_truncated++;
			rx_head = rx_frame_start;
		}
		rx_in_frame = 1;
		rx_frame_start = rx_head;
		rx_frame_len = 0;
	} else if (!rx_in_frame) {
		rx_garbage++;
		isr_cycles += HX_COST;
		return;
	}
	uint8_t nxt = (uint8_t)(rx_head + 1u);
	if (nxt == rx_tail) {
		rx_overflow++;
		rx_head = rx_frame_start;
		rx_in_frame = 0;
	} else if (rx_frame_len >= RX_FRAME_MAX) {
		rx_overlong++;
		rx_head = rx_frame_start;
		rx_in_frame = 0;
	} else {
		rx_ring[rx_head] = b;
		rx_head = nxt;
		rx_frame_len++;
		if (b == MK_END) {
			rx_in_frame = 0;
			rx_ring[rx_frame_start] = rx_frame_len; /* the '#' slot: length prefix */
			rx_committed = nxt;
			rx_frames++;
		}
	}
	isr_cycles += HX_COST;
}

/* ---- USART0 transmit ---------------------------------------------------- */

static const uint8_t *tx_frame, *tx_next;
static uint16_t tx_len, tx_next_len, tx_pos;
static volatile uint8_t tx_active;
static volatile uint16_t tx_frames;
static uint8_t tx_buf_a[96], tx_buf_b[96];

void __vector_hx_usart0_udre(void)
{
	if (tx_pos < tx_len) {
		HX_REG(UDR0) = tx_frame[tx_pos];
		tx_pos++;
		isr_cycles += HX_COST;
		return;
	}
	tx_frames++;
	if (tx_next_len) {
		tx_frame = tx_next;
		tx_len = tx_next_len;
		tx_next_len = 0;
		HX_REG(UDR0) = tx_frame[0];
		tx_pos = 1;
	} else {
		tx_len = 0;
		tx_pos = 0;
		tx_active = 0;
		HX_REG(UCSR0B) &= (uint8_t)~_BV(UDRIE0);
	}
	isr_cycles += HX_COST;
}

/* ---- R/C: S.Bus on USART1, PPM on TIMER1 capture ------------------------ */

#define N_RC 16u
#define SBUS_FRAME_BYTES 25u
#define SBUS_START 0x0Fu
#define SBUS_END 0x00u
#define SBUS_GAP_MS 2u

static uint8_t sbus_a[SBUS_FRAME_BYTES], sbus_b[SBUS_FRAME_BYTES];
static uint8_t *sbus_buf = sbus_a;
static uint8_t *volatile sbus_ready = sbus_b;
static uint8_t sbus_pos, sbus_bad;
static uint16_t sbus_last_byte_ms;
static volatile uint8_t sbus_flagged;
static volatile uint16_t sbus_errors;

void __vector_hx_usart1_rx(void)
{
	uint8_t status = HX_REG(UCSR1A);
	uint8_t byte = HX_REG(UDR1);
	uint16_t now = ms;
	if ((uint16_t)(now - sbus_last_byte_ms) >= SBUS_GAP_MS) {
		sbus_pos = 0;
		sbus_bad = 0;
	}
	sbus_last_byte_ms = now;
	if (status & (uint8_t)(_BV(FE1) | _BV(UPE1)))
		sbus_bad = 1;
	uint8_t pos = sbus_pos;
	if (pos < SBUS_FRAME_BYTES) {
		sbus_buf[pos] = byte;
		pos++;
		sbus_pos = pos;
		if (pos == SBUS_FRAME_BYTES) {
			if (!sbus_bad && sbus_buf[0] == SBUS_START &&
			    sbus_buf[SBUS_FRAME_BYTES - 1u] == SBUS_END) {
				uint8_t *t = sbus_ready; /* swap, no copy */
				sbus_ready = sbus_buf;
				sbus_buf = t;
				sbus_flagged = 1;
			} else {
				sbus_errors++;
			}
		}
	}
	isr_cycles += HX_COST;
}

#define PPM_SYNC_MIN_TICKS 7500u
#define PPM_WIDTH_MIN_TICKS 2000u
#define PPM_WIDTH_MAX_TICKS 5500u
#define PPM_CENTRE_TICKS 3750
#define PPM_HALF_RANGE_TICKS 1250
#define PPM_MIN_CHANNELS 4u
#define STICK_MAX 1000

static uint16_t ppm_last_edge;
static uint8_t ppm_index = 0xFF;
static uint16_t ppm_work[N_RC]; /* periods, TIMER1 ticks */
static volatile uint16_t ppm_channels[N_RC];
static volatile uint8_t ppm_count, ppm_frames;
static volatile uint16_t ppm_errors;

static int16_t clamp_stick(int32_t v)
{
	return (int16_t)(v < -STICK_MAX ? -STICK_MAX : v > STICK_MAX ? STICK_MAX : v);
}

void __vector_hx_timer1_capt(void)
{
	uint16_t edge = HX_REG(ICR1);
	uint16_t width = (uint16_t)(edge - ppm_last_edge);
	ppm_last_edge = edge;
	if (width >= PPM_SYNC_MIN_TICKS) {
		if (ppm_index != 0xFF && ppm_index >= PPM_MIN_CHANNELS) {
			for (uint8_t i = 0; i < ppm_index; i++)
				ppm_channels[i] = ppm_work[i];
			ppm_count = ppm_index;
			ppm_frames++;
		}
		ppm_index = 0;
	} else if (ppm_index != 0xFF) {
		if (width >= PPM_WIDTH_MIN_TICKS && width <= PPM_WIDTH_MAX_TICKS && ppm_index < N_RC) {
			ppm_work[ppm_index] = width;
			ppm_index++;
		} else {
			ppm_errors++;
			ppm_index = 0xFF;
		}
	}
	isr_cycles += HX_COST;
}

/* ---- TWI master (motors) ------------------------------------------------ */

#define N_MOTORS 6u
#define TELEMETRY_BYTES 3u
#define PARAM_READ_BYTES 5u
#define PARAM_READ_MARKER 0xC6u
#define ROUND_SETPOINTS 0u
#define ROUND_PARAMS 1u
#define ROUND_PARAM_READ 2u
#define TWCR_GO ((uint8_t)(_BV(TWINT) | _BV(TWEN) | _BV(TWIE)))
#define TWCR_START ((uint8_t)(TWCR_GO | _BV(TWSTA)))
#define TWCR_STOP ((uint8_t)(_BV(TWINT) | _BV(TWEN) | _BV(TWSTO)))
#define TWCR_GO_ACK ((uint8_t)(TWCR_GO | _BV(TWEA)))

static uint8_t setpoints[N_MOTORS];
static volatile uint8_t setpoints_law[N_MOTORS];
static uint8_t param_blk[7], param_len = sizeof(param_blk);
static uint8_t current_da[N_MOTORS], max_setpoint[N_MOTORS], temperature_c[N_MOTORS];
static volatile uint8_t present, answered, missing, busy;
static volatile uint16_t rounds, no_answer, bus_errors, skipped;
static volatile int8_t param_result = -1;
static uint8_t twi_kind, twi_motor, twi_last, twi_reading;
static const uint8_t *twi_tx;
static uint8_t twi_tx_len, twi_tx_pos, twi_rx[PARAM_READ_BYTES], twi_rx_pos, twi_round_answered;
static uint8_t twi_rx_len = TELEMETRY_BYTES; /* set per round: PARAM_READ_BYTES for a read */
static uint8_t params_read[4], param_read_ok;

#if HX_REVERSIBLE_ROTOR
/*
 * NOT THE HARDWARE (BuildOptions.reversible_rotor, firmware/motors.py): a build with a
 * reversible rotor may give one motor's write a second byte, the direction marker
 * 0xE0 / 0xE1.  marker_motor_law / marker_law are the main program's (0xFF: none),
 * latched for the round by step 7.  Compiled only into that build: the hardware
 * build is byte for byte (and cycle for cycle) the code without it.
 */
static volatile uint8_t marker_motor_law = 0xFFu, marker_law = 0xE0u;
static uint8_t marker_motor = 0xFFu, sp_marker[2];
#endif

static void twi_load_motor(void)
{
	twi_reading = 0;
	if (twi_kind != ROUND_SETPOINTS) {
		/* a parameter write (param_blk: 0, 0xC5, 4 values, checksum) or read (0, 0xC6) */
		twi_tx = param_blk;
		twi_tx_len = param_len;
	} else {
#if HX_REVERSIBLE_ROTOR
		if (twi_motor == marker_motor) {
			sp_marker[0] = setpoints[twi_motor];
			twi_tx = sp_marker;
			twi_tx_len = 2;
		} else
#endif
		{
			twi_tx = &setpoints[twi_motor];
			twi_tx_len = 1;
		}
	}
	twi_tx_pos = 0;
	twi_rx_pos = 0;
}

static void twi_finish(void)
{
	busy = 0;
	rounds++;
	if (twi_kind == ROUND_SETPOINTS)
		answered = twi_round_answered;
	else
		param_result = twi_round_answered ? 0 : 2;
}

static void twi_next_motor(void)
{
	if (twi_motor < twi_last) {
		twi_motor++;
		twi_load_motor();
		HX_REG(TWCR) = TWCR_START;
	} else {
		HX_REG(TWCR) = TWCR_STOP;
		twi_finish();
	}
}

void __vector_hx_twi(void)
{
	uint8_t status = HX_REG(TWSR) & 0xF8u;
	uint8_t i = twi_motor;
	switch (status) {
	case 0x08: /* START */
	case 0x10: { /* REPEATED START */
		uint8_t addr = (uint8_t)(0x52u + 2u * i);
		HX_REG(TWDR) = twi_reading ? (uint8_t)(addr | 1u) : addr;
		HX_REG(TWCR) = TWCR_GO;
		break;
	}
	case 0x18: /* SLA+W acknowledged */
	case 0x28: /* data acknowledged */
		if (twi_tx_pos < twi_tx_len) {
			HX_REG(TWDR) = twi_tx[twi_tx_pos];
			twi_tx_pos++;
			HX_REG(TWCR) = TWCR_GO;
		} else {
			twi_reading = 1;
			HX_REG(TWCR) = TWCR_START;
		}
		break;
	case 0x20: /* SLA+W not acknowledged */
	case 0x30: /* data not acknowledged */
	case 0x48: /* SLA+R not acknowledged */
		no_answer++;
		twi_next_motor();
		break;
	case 0x40: /* SLA+R acknowledged */
		HX_REG(TWCR) = TWCR_GO_ACK;
		break;
	case 0x50: /* data received, ACK sent */
		twi_rx[twi_rx_pos] = HX_REG(TWDR);
		twi_rx_pos++;
		HX_REG(TWCR) = twi_rx_pos < (uint8_t)(twi_rx_len - 1u) ? TWCR_GO_ACK : TWCR_GO;
		break;
	case 0x58: /* data received, NACK sent: the last telemetry byte */
		twi_rx[twi_rx_pos] = HX_REG(TWDR);
		if (twi_kind == ROUND_PARAM_READ) {
			params_read[0] = twi_rx[0];
			params_read[1] = twi_rx[1];
			params_read[2] = twi_rx[2];
			params_read[3] = twi_rx[3];
			param_read_ok = (uint8_t)(twi_rx[0] + twi_rx[1] + twi_rx[2] + twi_rx[3]) == twi_rx[4];
		} else {
			current_da[i] = twi_rx[0];
			max_setpoint[i] = twi_rx[1];
			temperature_c[i] = twi_rx[2];
		}
		twi_round_answered |= (uint8_t)(1u << i);
		twi_next_motor();
		break;
	case 0x38: /* arbitration lost */
		bus_errors++;
		twi_load_motor();
		HX_REG(TWCR) = TWCR_START;
		break;
	default: /* bus error (0x00) or a status a master never expects */
		bus_errors++;
		HX_REG(TWCR) = TWCR_STOP;
		twi_finish();
		break;
	}
	isr_cycles += HX_COST;
}

/* ---- TIMER3_COMPA (128 Hz) and the indicators -------------------------- */

#define FRAME_CYCLES 156248UL /* (19530 + 1) * 8 */
#define TICKS_PER_SLOT 16u
#define LED_GREEN _BV(PB1)
#define LED_RED _BV(PB0)
#define BUZZER _BV(PC7)

static volatile uint32_t frames, isr_cycles_frame;
static volatile uint8_t loop_busy, frame_flag;
static volatile uint16_t overruns, isr_load_permille;
static uint8_t t3_div;
static volatile uint8_t ind_green, ind_red = 0xFF, ind_buzzer, ind_beeps;
static uint8_t ind_beep_phase, ind_slot;

static void indicators_update(void)
{
	uint8_t s = ind_slot;
	uint8_t bit = (uint8_t)(1u << s);
	uint8_t buzz;
	if (ind_beeps) {
		buzz = ind_beep_phase == 0;
		ind_beep_phase ^= 1u;
		if (ind_beep_phase == 0)
			ind_beeps--;
	} else {
		buzz = (ind_buzzer & bit) != 0;
	}
	uint8_t pb = PORTB & (uint8_t)~(LED_GREEN | LED_RED);
	PORTB = pb | ((ind_green & bit) ? LED_GREEN : 0) | ((ind_red & bit) ? LED_RED : 0);
	PORTC = (uint8_t)((PORTC & (uint8_t)~BUZZER) | (buzz ? BUZZER : 0));
	ind_slot = (uint8_t)((s + 1u) & 7u);
}

void __vector_hx_timer3(void)
{
	frames++;
	if (loop_busy)
		overruns++;
	frame_flag = 1;
	isr_cycles_frame = isr_cycles; /* the main loop divides */
	isr_cycles = 0;
	t3_div++;
	if (t3_div >= TICKS_PER_SLOT) {
		t3_div = 0;
		indicators_update();
		isr_cycles += HX_COST;
		return;
	}
	isr_cycles += HX_COST;
}

/* ---- main-loop step 2: S.Bus decode / PPM frame ------------------------- */

#define SBUS_FLAG_FRAME_LOST 0x04u
#define SBUS_FLAG_FAILSAFE 0x08u
#define SBUS_CENTRE 992
#define SBUS_HALF_RANGE 800
#define RECEIVER_PPM 0u
#define RECEIVER_SBUS 1u

static uint8_t rc_receiver = RECEIVER_SBUS;
static int16_t sbus_channels[N_RC], rc_channels[N_RC];
static uint8_t sbus_failsafe, rc_have_frame, ppm_seen;
static uint16_t sbus_frames, sbus_lost_frames, rc_last_frame_ms;

void hx_step2(void)
{
	if (sbus_flagged) {
		sbus_flagged = 0;
		const uint8_t *frame = sbus_ready;
		uint8_t flags = frame[SBUS_FRAME_BYTES - 2u];
		sbus_failsafe = (flags & SBUS_FLAG_FAILSAFE) != 0;
		uint8_t lost = (flags & SBUS_FLAG_FRAME_LOST) != 0;
		if (lost)
			sbus_lost_frames++;
		if (!sbus_failsafe && !lost) {
			uint32_t bits = 0;
			uint8_t nbits = 0, k = 1;
			for (uint8_t c = 0; c < N_RC; c++) {
				while (nbits < 11u) {
					bits |= (uint32_t)frame[k] << nbits;
					nbits += 8u;
					k++;
				}
				int32_t d = ((int32_t)(bits & 0x7FFu) - SBUS_CENTRE) * STICK_MAX;
				sbus_channels[c] = clamp_stick(d / SBUS_HALF_RANGE);
				bits >>= 11;
				nbits -= 11u;
			}
			sbus_frames++;
			if (rc_receiver == RECEIVER_SBUS) {
				memcpy(rc_channels, sbus_channels, sizeof(rc_channels));
				rc_last_frame_ms = ms;
				rc_have_frame = 1;
			}
		}
	}
	if (rc_receiver == RECEIVER_PPM && ppm_frames != ppm_seen) {
		uint16_t widths[N_RC];
		cli();
		ppm_seen = ppm_frames;
		uint8_t n = ppm_count;
		for (uint8_t c = 0; c < n; c++)
			widths[c] = ppm_channels[c];
		sei();
		for (uint8_t c = 0; c < N_RC; c++) {
			int32_t d = ((int32_t)widths[c] - PPM_CENTRE_TICKS) * STICK_MAX;
			rc_channels[c] = c < n ? clamp_stick(d / PPM_HALF_RANGE_TICKS) : 0;
		}
		rc_last_frame_ms = ms;
		rc_have_frame = 1;
	}
}

/* ---- main-loop step 3: sensors ------------------------------------------ */

#define ADC_PRESSURE 3u
#define ADC_BATTERY 4u
#define BATTERY_MV_NUM 33000UL /* 3000 mV x 11 */
#define BATTERY_MV_DEN 12288UL /* 1024 x 12 */

static uint16_t neutral[N_ADC] = {6000, 6000, 6000, 0, 0, 6000, 6000, 6000};
static int16_t sensor[N_ADC];
static uint16_t battery_mv;

/* the critical section of step 3 (also timed alone: hx_step3_critical) */
static inline __attribute__((always_inline)) void step3_copy(uint16_t *sums)
{
	cli();
	for (uint8_t ch = 0; ch < N_ADC; ch++) {
		uint16_t s = adc_sums[ch];
		sums[ch] = ring_size[ch] == 12u ? s : (uint16_t)(s * 3u);
	}
	sei();
}

static uint16_t crit_sums[N_ADC];

void hx_step3_critical(void)
{
	step3_copy(crit_sums);
}

void hx_step3(void)
{
	uint16_t sums[N_ADC];
	step3_copy(sums);
	for (uint8_t ch = 0; ch < N_ADC; ch++)
		sensor[ch] = (ch == ADC_PRESSURE || ch == ADC_BATTERY)
				     ? (int16_t)sums[ch]
				     : (int16_t)(sums[ch] - neutral[ch]);
	battery_mv = (uint16_t)((uint32_t)sums[ADC_BATTERY] * BATTERY_MV_NUM / BATTERY_MV_DEN);
}

/* ---- main-loop step 7: report the last round, start the next ------------ */

#define ALL_MOTORS 0x3Fu

static volatile uint8_t new_missing;

void hx_step7(void)
{
	if (busy) {
		skipped++;
		return;
	}
	uint8_t now_missing = present & (uint8_t)~answered & ALL_MOTORS;
	new_missing = now_missing & (uint8_t)~missing;
	missing = now_missing;
	for (uint8_t k = 0; k < N_MOTORS; k++)
		setpoints[k] = setpoints_law[k];
#if HX_REVERSIBLE_ROTOR
	marker_motor = marker_motor_law;
	sp_marker[1] = marker_law;
#endif
	twi_kind = ROUND_SETPOINTS;
	twi_motor = 0;
	twi_last = N_MOTORS - 1u;
	twi_round_answered = 0;
	twi_load_motor();
	busy = 1;
	HX_REG(TWCR) = TWCR_START;
}

/* ---- main-loop step 4: modes (firmware/modes.py Modes.step) and the rest of
 * step 4 in firmware/main.py (R/C signal check, sticks, position-hold switch,
 * indicator patterns) ---------------------------------------------------- */

#define MODE_INHIBITED 0u
#define MODE_STARTING 1u
#define MODE_RUNNING 2u
#define MODE_STOPPING 3u
#define MODE_CALIBRATING 4u
#define STICK_HOLD_MS 1000u
#define THROTTLE_LOW 50
#define THROTTLE_HIGH 950
#define YAW_FULL 900
#define STARTING_MS 500u
#define STOPPING_MS 250u
#define IN_AIR_THROTTLE 300
#define IN_AIR_MS 500u
#define ON_GROUND_THROTTLE 100
#define ON_GROUND_MS 2000u
#define FAILSAFE_DESCENT_MS 20000u
#define LOW_BATTERY_MS 1000u
#define LOW_BATTERY_HYST_MV_PER_CELL 100u
#define BATTERY_LIMIT_MV_PER_CELL 3300u
#define B_TAKEOFF 0x10u
#define B_LAND 0x20u
#define TOUCHDOWN_DEPTH_MM 150
#define TOUCHDOWN_SPEED_MM_S 250
#define TOUCHDOWN_MS 300u
#define FALLBACK_LAND_MS 5000u
#define FALLBACK_TOUCHDOWN_MS 1500u
#define FALLBACK_STALL_MM 100
#define LIMIT_SINK_MM_PER_MS_SHIFT 2u
#define VISION_STALE_MS 500u
#define CMD_NONE 0u
#define CMD_START 1u
#define CMD_STOP 2u
#define CMD_CALIBRATE 3u
#define POS_HOLD_THRESHOLD 500
#define PATTERN_OFF 0x00u
#define PATTERN_ON 0xFFu
#define PATTERN_1HZ 0x0Fu
#define PATTERN_2HZ 0x33u
#define PATTERN_4HZ 0x55u
#define PATTERN_TWO_BEEPS 0x05u

/* the settings step 4 reads (firmware/eeprom.py Settings) */
static uint16_t st_failsafe_timeout_ms = 500;
static uint8_t st_ch_throttle = 2, st_ch_yaw = 3, st_ch_pos_hold = 5;
static int16_t st_failsafe_throttle = 400;
static uint16_t st_low_battery_mv_per_cell = 3400;
static uint8_t cells = 4;

static uint8_t mode, in_air, failsafe, rc_lost, low_battery, calibration_requested;
static int16_t mode_throttle;
static uint8_t m_cmd;
static uint16_t cmd_since, mode_since, air_since, ground_since, failsafe_since, batt_since;
static uint8_t batt_low_pending;
static uint8_t battery_limit, limit_landed, blim_pending;
static uint16_t blim_since, limit_start_refused;
/* vision flight (firmware/modes.py Modes.vision_step) and the battery limit's descent */
static uint8_t vision_air, vision_landed, vision_fallback, fallback_sinking, pilot_low;
static uint16_t td_since, lost_since, fb_since, touchdowns;
static int16_t fb_alt;
static uint8_t blim_tracking, blim_d_valid, blim_windows;
static uint16_t blim_target_since, blim_win_since;
static int16_t blim_win_alt;
static int32_t blim_d_mm;
/* the vision estimate step 4 reads (firmware/main.py Firmware.vision, vision_ms) and the
 * law's altitude estimate of the last frame (law_out.alt_mm) */
static uint8_t vis_have, vis_flags;
static int32_t vis_pos_d, vis_target_d;
static int16_t vis_vel_d, law_alt_mm;
static uint16_t vis_ms;
static uint16_t transitions;
static uint8_t position_hold, position_hold_queued;
static uint8_t eeprom_defaults, pressure_ok = 1, calibration_fault;

static void mode_enter(uint8_t m)
{
	mode = m;
	mode_since = ms;
	transitions++;
}

static uint8_t stick_command(int16_t throttle, int16_t yaw)
{
	if (throttle < THROTTLE_LOW && yaw < -YAW_FULL)
		return CMD_START;
	if (throttle < THROTTLE_LOW && yaw > YAW_FULL)
		return CMD_STOP;
	if (throttle > THROTTLE_HIGH && yaw < -YAW_FULL)
		return CMD_CALIBRATE;
	return CMD_NONE;
}

static int16_t rc_stick(uint8_t channel)
{
	return channel < N_RC ? rc_channels[channel] : 0;
}

static void modes_step(uint8_t rc_ok, int16_t throttle, int16_t yaw)
{
	uint16_t now = ms;
	rc_lost = !rc_ok;
	uint8_t cmd = rc_ok ? stick_command(throttle, yaw) : CMD_NONE;
	if (cmd != m_cmd) {
		m_cmd = cmd;
		cmd_since = now;
	}
	uint8_t held = cmd != CMD_NONE && (uint16_t)(now - cmd_since) >= STICK_HOLD_MS;
	uint16_t in_mode_ms = (uint16_t)(now - mode_since);
	uint16_t limit_mv = (uint16_t)(cells * BATTERY_LIMIT_MV_PER_CELL);
	switch (mode) {
	case MODE_INHIBITED:
		if (held && cmd == CMD_START && cells > 0 && battery_mv < limit_mv) {
			/* below the battery limit: no flight (a new hold is needed) */
			cmd_since = now;
			m_cmd = CMD_NONE;
			limit_start_refused++;
		} else if (held && cmd == CMD_START) {
			mode_enter(MODE_STARTING);
			cmd_since = now;
			m_cmd = CMD_NONE;
		} else if (held && cmd == CMD_CALIBRATE) {
			calibration_requested = 1;
			mode_enter(MODE_CALIBRATING);
			m_cmd = CMD_NONE;
		}
		break;
	case MODE_STARTING:
		if (!rc_ok)
			mode_enter(MODE_STOPPING);
		else if (in_mode_ms >= STARTING_MS)
			mode_enter(MODE_RUNNING);
		break;
	case MODE_RUNNING:
		if (held && cmd == CMD_STOP && !in_air) {
			mode_enter(MODE_STOPPING);
			m_cmd = CMD_NONE;
		}
		break;
	case MODE_STOPPING:
		if (in_mode_ms >= STOPPING_MS)
			mode_enter(MODE_INHIBITED);
		break;
	case MODE_CALIBRATING:
		if (!calibration_requested)
			mode_enter(MODE_INHIBITED);
		break;
	default:
		break;
	}
	if (mode != MODE_RUNNING) {
		in_air = 0;
		air_since = now;
		ground_since = now;
	} else {
		if (throttle <= IN_AIR_THROTTLE || !rc_ok || vision_landed || limit_landed)
			air_since = now;
		if (throttle >= ON_GROUND_THROTTLE || !rc_ok)
			ground_since = now;
		if (!in_air && (uint16_t)(now - air_since) >= IN_AIR_MS)
			in_air = 1;
		else if (in_air && !vision_air && (uint16_t)(now - ground_since) >= ON_GROUND_MS)
			in_air = 0;
	}
	mode_throttle = rc_ok ? throttle : 0;
	if (mode == MODE_RUNNING && !rc_ok) {
		if (!failsafe) {
			failsafe = 1;
			failsafe_since = now;
		}
		if (!in_air || (uint16_t)(now - failsafe_since) >= FAILSAFE_DESCENT_MS) {
			mode_enter(MODE_STOPPING);
			in_air = 0;
		} else {
			mode_throttle = st_failsafe_throttle;
		}
	} else if (rc_ok || mode != MODE_RUNNING) {
		failsafe = failsafe && !rc_ok && mode == MODE_STOPPING;
	}
	uint16_t threshold = (uint16_t)(cells * st_low_battery_mv_per_cell);
	if (cells > 0 && battery_mv < threshold) {
		if (!batt_low_pending) {
			batt_low_pending = 1;
			batt_since = now;
		}
		if ((uint16_t)(now - batt_since) >= LOW_BATTERY_MS)
			low_battery = 1;
	} else {
		batt_low_pending = 0;
		if (battery_mv >= threshold + cells * LOW_BATTERY_HYST_MV_PER_CELL)
			low_battery = 0;
	}
	/* battery limit, latched until the motors stop */
	if (mode != MODE_RUNNING) {
		battery_limit = limit_landed = blim_pending = 0;
	} else if (!battery_limit) {
		if (in_air && cells > 0 && battery_mv < limit_mv) {
			if (!blim_pending) {
				blim_pending = 1;
				blim_since = now;
			}
			if ((uint16_t)(now - blim_since) >= LOW_BATTERY_MS)
				battery_limit = 1;
		} else {
			blim_pending = 0;
		}
	}
}

static void limit_descent(uint8_t valid, int32_t pos_d_mm, int16_t alt_mm)
{
	uint16_t now = ms;
	if (!blim_tracking) {
		blim_tracking = 1;
		blim_d_valid = 0;
		blim_win_since = now;
		blim_win_alt = alt_mm;
		blim_windows = 0;
	}
	if (valid && !blim_d_valid) {
		blim_d_valid = 1;
		blim_d_mm = pos_d_mm;
		blim_target_since = now;
	} else if (blim_d_valid) {
		uint16_t steps = (uint16_t)(now - blim_target_since) >> LIMIT_SINK_MM_PER_MS_SHIFT;
		blim_d_mm += steps;
		blim_target_since += (uint16_t)(steps << LIMIT_SINK_MM_PER_MS_SHIFT);
	}
	if ((uint16_t)(now - blim_win_since) >= FALLBACK_TOUCHDOWN_MS) {
		uint8_t stalled = (int32_t)blim_win_alt - alt_mm < FALLBACK_STALL_MM;
		if (blim_windows < 2)
			blim_windows++;
		blim_win_since = now;
		blim_win_alt = alt_mm;
		if (stalled && blim_windows >= 2) {
			limit_landed = 1;
			in_air = 0;
			vision_air = vision_fallback = fallback_sinking = 0;
			air_since = now;
			ground_since = now;
		}
	}
}

static void vision_step(uint8_t valid, uint8_t flags, int32_t pos_d_mm, int32_t target_d_mm,
			int16_t vel_d_mm_s, int16_t pilot_throttle, int16_t alt_mm)
{
	uint16_t now = ms;
	if (mode != MODE_RUNNING) {
		vision_air = vision_landed = vision_fallback = 0;
		fallback_sinking = pilot_low = 0;
		blim_tracking = 0;
		td_since = now;
		lost_since = now;
		return;
	}
	if (vision_air && !in_air) /* the failsafe ended the flight */
		vision_air = 0;
	if (battery_limit && !limit_landed)
		limit_descent(valid, pos_d_mm, alt_mm);
	if (valid && (flags & B_TAKEOFF) && !(flags & B_LAND) && !in_air && !battery_limit) {
		in_air = 1; /* aggressive take-off: airborne from this frame */
		vision_air = 1;
		vision_landed = 0;
		td_since = now;
	}
	if (vision_landed) { /* the pilot takes over: throttle down, then up */
		if (pilot_throttle < ON_GROUND_THROTTLE)
			pilot_low = 1;
		else if (pilot_low && pilot_throttle > IN_AIR_THROTTLE && !battery_limit)
			vision_landed = 0;
	}
	uint8_t fallback = vision_air && !valid;
	if (!fallback) {
		lost_since = now;
		fallback_sinking = 0;
	} else if (!fallback_sinking &&
		   ((uint16_t)(now - lost_since) >= FALLBACK_LAND_MS || battery_limit)) {
		fallback_sinking = 1;
		fb_since = now;
		fb_alt = alt_mm;
	}
	vision_fallback = fallback;
	uint8_t touchdown = 0;
	if (valid) {
		uint8_t stalled = vision_air && (flags & B_LAND) &&
				  target_d_mm - pos_d_mm >= TOUCHDOWN_DEPTH_MM &&
				  vel_d_mm_s > -TOUCHDOWN_SPEED_MM_S && vel_d_mm_s < TOUCHDOWN_SPEED_MM_S;
		if (!stalled)
			td_since = now;
		else if ((uint16_t)(now - td_since) >= TOUCHDOWN_MS)
			touchdown = 1;
	} else {
		td_since = now;
		if (fallback_sinking && (uint16_t)(now - fb_since) >= FALLBACK_TOUCHDOWN_MS) {
			touchdown = (int32_t)fb_alt - alt_mm < FALLBACK_STALL_MM;
			fb_since = now;
			fb_alt = alt_mm;
		}
	}
	if (touchdown) {
		in_air = 0;
		vision_air = vision_fallback = fallback_sinking = 0;
		vision_landed = 1;
		pilot_low = 0;
		touchdowns++;
		air_since = now;
		ground_since = now;
	}
}

static void update_indicators(void)
{
	if (mode == MODE_CALIBRATING)
		ind_green = PATTERN_1HZ;
	else if (mode == MODE_INHIBITED)
		ind_green = PATTERN_ON;
	else
		ind_green = PATTERN_2HZ;
	uint8_t warn = eeprom_defaults || missing || rc_lost || !pressure_ok || calibration_fault;
	if (failsafe || low_battery)
		ind_red = PATTERN_4HZ;
	else
		ind_red = warn ? PATTERN_ON : PATTERN_OFF;
	if (failsafe)
		ind_buzzer = PATTERN_4HZ;
	else if (low_battery)
		ind_buzzer = PATTERN_TWO_BEEPS;
	else
		ind_buzzer = PATTERN_OFF;
}

void hx_step4(void)
{
	uint8_t rc_ok = rc_have_frame && (uint16_t)(ms - rc_last_frame_ms) < st_failsafe_timeout_ms;
	int16_t throttle = rc_ok ? (int16_t)((rc_stick(st_ch_throttle) + STICK_MAX) >> 1) : 0;
	int16_t yaw = rc_ok ? rc_stick(st_ch_yaw) : 0;
	modes_step(rc_ok, throttle, yaw);
	uint8_t valid = vis_have && (uint16_t)(ms - vis_ms) < VISION_STALE_MS && (vis_flags & 1u);
	vision_step(valid, valid ? vis_flags : 0, valid ? vis_pos_d : 0, valid ? vis_target_d : 0,
		    valid && (vis_flags & 2u) ? vis_vel_d : 0, throttle, law_alt_mm);
	uint8_t hold = rc_ok && rc_stick(st_ch_pos_hold) > POS_HOLD_THRESHOLD;
	if (hold != position_hold) {
		position_hold = hold;
		position_hold_queued = 1;
	}
	update_indicators();
}

/* ---- main-loop step 1 with no frame, step 8 with nothing to send
 * (firmware/main.py _serial_input, mk_serial.py MkSerial.lapse / output) -- */

#define DEBUG_LAPSE_MS 4000u
#define MOTOR_TEST_HOLD_MS 500u
#define ANSWER_QUEUE_LEN 8u

static uint16_t debug_interval_ms, debug_last_request, debug_deadline;
static uint8_t debug_pending, n_answers;
static uint8_t motor_test_active, motor_test[N_MOTORS];
static uint16_t motor_test_since;

static uint8_t check_delay(uint16_t deadline)
{
	uint16_t now = ms;
	return ((uint16_t)(deadline - now) & 0x8000u) != 0 || deadline == now;
}

void hx_step1_idle(void)
{
	if (rx_tail != rx_committed)
		return; /* a frame: decoded and acted on (measured codec + estimate) */
	if (debug_interval_ms && (uint16_t)(ms - debug_last_request) >= DEBUG_LAPSE_MS) {
		debug_interval_ms = 0;
		debug_pending = 0;
	}
	if (motor_test_active &&
	    ((uint16_t)(ms - motor_test_since) >= MOTOR_TEST_HOLD_MS ||
	     !(mode == MODE_INHIBITED && !in_air))) {
		motor_test_active = 0;
		memset(motor_test, 0, sizeof(motor_test));
	}
}

/* returns 1 when a frame is to be encoded (then the measured codec is charged) */
uint8_t hx_step8_check(void)
{
	if (debug_interval_ms && check_delay(debug_deadline)) {
		debug_pending = 1;
		uint16_t nxt = (uint16_t)(debug_deadline + debug_interval_ms);
		debug_deadline = !check_delay(nxt) ? nxt : (uint16_t)(ms + debug_interval_ms);
	}
	if (tx_next_len)
		return 0; /* the next-frame slot is full */
	if (n_answers)
		return 1;
	if (debug_pending)
		return 1;
	return 0;
}

void hx_step8_idle(void)
{
	(void)hx_step8_check();
}

/* ---- start of the loop: handler load; end of the loop: accounting ------- */

#define TIMER3_TOP_PLUS_1 19531UL
#define TIMER3_PRESCALER 8UL
#define CYCLES_PER_US 20UL

static uint32_t start_frame, loop_us, loop_max_us, loops;
static uint16_t start_tcnt;

static inline __attribute__((always_inline)) uint32_t load_copy(void)
{
	cli(); /* a uint32_t the TIMER3 handler writes */
	uint32_t c = isr_cycles_frame;
	sei();
	return c;
}

static volatile uint32_t crit_u32;

void hx_load_permille_critical(void)
{
	crit_u32 = load_copy();
}

void hx_load_permille(void)
{
	uint32_t c = load_copy();
	isr_load_permille = (uint16_t)(c * 1000UL / FRAME_CYCLES);
}

void hx_step_accounting(void)
{
	uint32_t elapsed = (frames - start_frame) * TIMER3_TOP_PLUS_1 + HX_REG(TCNT3) - start_tcnt;
	loop_us = elapsed * TIMER3_PRESCALER / CYCLES_PER_US;
	if (loop_us > loop_max_us)
		loop_max_us = loop_us;
	loops++;
	loop_busy = 0;
}

/* ---- measurement: paths ------------------------------------------------- */

void hx_empty_handler(void)
{
	__asm__ __volatile__("reti");
}

/* path numbers: emulator/testbed/avr/handler_costs.py PATHS */
enum {
	P_EMPTY = 0,
	P_T2_TICK = 1,
	P_T2_MS = 2,
	P_ADC_HIGH = 10,
	P_ADC_HIGH_WRAP = 11,
	P_ADC_LOW = 12,
	P_ADC_LOW_WRAP = 13,
	P_ADC_REFRESH = 14,
	P_ADC_HIGH_SKIP = 15,
	P_RX_DATA = 20,
	P_RX_START = 21,
	P_RX_RESTART = 22,
	P_RX_EOF = 23,
	P_RX_GARBAGE = 24,
	P_RX_OVERFLOW = 25,
	P_RX_OVERLONG = 26,
	P_UDRE_BYTE = 30,
	P_UDRE_NEXT = 31,
	P_UDRE_STOP = 32,
	P_RX1_BYTE = 40,
	P_RX1_GAP = 41,
	P_RX1_ERROR = 42,
	P_RX1_FRAME = 43,
	P_RX1_BAD = 44,
	P_RX1_FULL = 45,
	P_CAPT_CHANNEL = 50,
	P_CAPT_SYNC_FRAME = 51,
	P_CAPT_SYNC_IDLE = 52,
	P_CAPT_ERROR = 53,
	P_CAPT_IGNORED = 54,
	P_TWI_START = 60,
	P_TWI_REP_START = 61,
	P_TWI_MT_SLA_ACK = 62,
	P_TWI_MT_DATA_ACK = 63,
	P_TWI_MT_DATA_ACK_READ = 64,
	P_TWI_MT_SLA_NACK_NEXT = 65,
	P_TWI_MT_SLA_NACK_STOP = 66,
	P_TWI_MT_DATA_NACK_NEXT = 67,
	P_TWI_MT_DATA_NACK_STOP = 68,
	P_TWI_MR_SLA_NACK_NEXT = 69,
	P_TWI_MR_SLA_NACK_STOP = 70,
	P_TWI_MR_SLA_ACK = 71,
	P_TWI_MR_DATA_ACK = 72,
	P_TWI_MR_DATA_NACK_NEXT = 73,
	P_TWI_MR_DATA_NACK_STOP = 74,
	P_TWI_ARB_LOST = 75,
	P_TWI_BUS_ERROR = 76,
	P_TWI_MR_DATA_NACK_STOP_PARAMS = 77,
	P_TWI_MR_DATA_NACK_STOP_PARAM_READ = 78,
	P_T3 = 80,
	P_T3_OVERRUN = 81,
	P_T3_IND = 82,
	P_T3_IND_BEEP = 83,
	P_T3_IND_OVERRUN = 84,
	P_T3_IND_BEEP_OVERRUN = 85,
	P_STEP2_IDLE = 90,
	P_STEP2_SBUS = 91,
	P_STEP2_SBUS_LOST = 92,
	P_STEP2_PPM = 93,
	P_STEP3 = 100,
	P_STEP7_START = 110,
	P_STEP7_BUSY = 111,
	P_LOAD_PERMILLE = 120,
	P_ACCOUNTING = 121,
	P_STEP3_CRITICAL = 130,
	P_LOAD_PERMILLE_CRITICAL = 131,
	P_STEP4 = 140,
	P_STEP1_IDLE = 150,
	P_STEP8_IDLE = 160,
};

/* a snapshot of the counters a path changes, to check it ran */
static uint16_t before;

static void adc_at(uint8_t pos, uint8_t wrap)
{
	adc_trigger = 1000; /* next trigger 1244, TCNT1 before it */
	hx_reg_TCNT1 = 1100;
	sched_pos = pos;
	uint8_t ch = schedule[pos];
	ring_pos[ch] = wrap ? (uint8_t)(ring_size[ch] - 1u) : 0;
	before = adc_refreshes;
}

static void twi_at(uint8_t status, uint8_t motor, uint8_t kind)
{
	HX_REG(TWSR) = status;
	twi_kind = kind;
	twi_motor = motor;
	twi_last = kind != ROUND_SETPOINTS ? motor : N_MOTORS - 1u;
	twi_rx_len = kind == ROUND_PARAM_READ ? PARAM_READ_BYTES : TELEMETRY_BYTES;
	if (kind == ROUND_PARAM_READ) {
		param_blk[0] = 0;
		param_blk[1] = PARAM_READ_MARKER;
		param_len = 2;
	} else {
		param_len = sizeof(param_blk);
	}
	twi_load_motor();
	busy = 1;
	before = rounds;
}

static void t3_at(uint16_t arg, uint8_t ind, uint8_t beep, uint8_t overrun)
{
	isr_cycles = (uint32_t)arg * 4u;
	t3_div = ind ? TICKS_PER_SLOT - 1u : 0;
	ind_beeps = beep;
	ind_beep_phase = 1;
	ind_slot = (uint8_t)(arg & 7u);
	ind_green = 0x33;
	loop_busy = overrun;
	before = overruns;
}

static void sbus_frame_at(uint16_t arg, uint8_t flags)
{
	/* 16 channels of 11 bits, each (arg + 97 * c) & 0x7FF */
	uint32_t bits = 0;
	uint8_t nbits = 0, k = 1;
	memset(sbus_ready, 0, SBUS_FRAME_BYTES);
	sbus_ready[0] = SBUS_START;
	for (uint8_t c = 0; c < N_RC; c++) {
		bits |= (uint32_t)((arg + 97u * c) & 0x7FFu) << nbits;
		nbits += 11u;
		while (nbits >= 8u) {
			sbus_ready[k++] = (uint8_t)bits;
			bits >>= 8;
			nbits -= 8u;
		}
	}
	sbus_ready[SBUS_FRAME_BYTES - 2u] = flags;
	sbus_flagged = 1;
	rc_receiver = RECEIVER_SBUS;
	before = sbus_frames;
}

hx_fn hx_prepare(uint8_t path, uint16_t arg)
{
	switch (path) {
	case P_EMPTY:
		return hx_empty_handler;
	case P_T2_TICK:
	case P_T2_MS:
		t2_ticks = path == P_T2_MS ? TICKS_PER_MS - 1u : 3u;
		before = ms;
		return __vector_hx_timer2;
	case P_ADC_HIGH:
	case P_ADC_HIGH_WRAP:
		hx_reg_ADC = arg;
		adc_at(0, path == P_ADC_HIGH_WRAP); /* schedule[0]: gyro roll, 12-ring */
		return __vector_hx_adc;
	case P_ADC_HIGH_SKIP:
		hx_reg_ADC = arg;
		adc_at(0, 0);
		hx_reg_TCNT1 = 1300; /* 1244 has passed: one slot skipped, 1488 */
		before = adc_missed;
		return __vector_hx_adc;
	case P_ADC_LOW:
	case P_ADC_LOW_WRAP:
		hx_reg_ADC = arg;
		adc_at(6, path == P_ADC_LOW_WRAP); /* schedule[6]: acc z, 4-ring */
		return __vector_hx_adc;
	case P_ADC_REFRESH:
		hx_reg_ADC = arg;
		adc_at(SAMPLES_PER_REFRESH - 1u, 1); /* the 12th visit of its channel: wraps */
		return __vector_hx_adc;
	case P_RX_DATA:
	case P_RX_START:
	case P_RX_RESTART:
	case P_RX_EOF:
	case P_RX_GARBAGE:
	case P_RX_OVERFLOW:
	case P_RX_OVERLONG:
		rx_head = 100;
		rx_tail = 0;
		rx_frame_start = 90;
		rx_frame_len = 10;
		rx_in_frame = path != P_RX_GARBAGE && path != P_RX_START;
		hx_reg_UDR0 = path == P_RX_EOF                                  ? MK_END
			      : (path == P_RX_START || path == P_RX_RESTART) ? MK_START
									     : 0x41u;
		if (path == P_RX_OVERFLOW)
			rx_tail = 101;
		if (path == P_RX_OVERLONG)
			rx_frame_len = RX_FRAME_MAX;
		before = (uint16_t)(rx_frames + rx_garbage + rx_truncated + rx_overlong + rx_overflow);
		return __vector_hx_usart0_rx;
	case P_UDRE_BYTE:
	case P_UDRE_NEXT:
	case P_UDRE_STOP:
		tx_frame = tx_buf_a;
		tx_len = 94;
		tx_pos = path == P_UDRE_BYTE ? 50u : 94u;
		tx_next = tx_buf_b;
		tx_next_len = path == P_UDRE_NEXT ? 94u : 0u;
		tx_active = 1;
		hx_reg_UCSR0B = _BV(UDRIE0) | _BV(TXEN0) | _BV(RXEN0) | _BV(RXCIE0);
		before = tx_frames;
		return __vector_hx_usart0_udre;
	case P_RX1_BYTE:
	case P_RX1_GAP:
	case P_RX1_ERROR:
	case P_RX1_FRAME:
	case P_RX1_BAD:
	case P_RX1_FULL:
		ms = 1000;
		sbus_last_byte_ms = path == P_RX1_GAP ? 990u : 1000u;
		hx_reg_UCSR1A = path == P_RX1_ERROR ? _BV(FE1) : 0u;
		hx_reg_UDR1 = SBUS_END;
		sbus_bad = 0;
		sbus_buf[0] = path == P_RX1_BAD ? 0x55u : SBUS_START;
		sbus_pos = path == P_RX1_FULL                              ? SBUS_FRAME_BYTES
			   : (path == P_RX1_FRAME || path == P_RX1_BAD) ? SBUS_FRAME_BYTES - 1u
									    : 10u;
		sbus_flagged = 0;
		before = sbus_errors;
		return __vector_hx_usart1_rx;
	case P_CAPT_CHANNEL:
	case P_CAPT_SYNC_FRAME:
	case P_CAPT_SYNC_IDLE:
	case P_CAPT_ERROR:
	case P_CAPT_IGNORED:
		ppm_last_edge = 1000;
		if (path == P_CAPT_CHANNEL) {
			hx_reg_ICR1 = (uint16_t)(1000u + arg); /* arg: the width, 2000..5500 */
			ppm_index = 3;
		} else if (path == P_CAPT_SYNC_FRAME) {
			hx_reg_ICR1 = 1000u + 9000u;
			ppm_index = (uint8_t)arg; /* channels of the frame, 4..16 */
		} else if (path == P_CAPT_SYNC_IDLE) {
			hx_reg_ICR1 = 1000u + 9000u;
			ppm_index = 0xFF;
		} else {
			hx_reg_ICR1 = 1000u + 6000u; /* too long for a channel, too short for sync */
			ppm_index = path == P_CAPT_ERROR ? 3u : 0xFFu;
		}
		before = path == P_CAPT_SYNC_FRAME ? ppm_frames : (uint16_t)(ppm_frames + ppm_errors);
		return __vector_hx_timer1_capt;
	case P_TWI_START:
		twi_at(0x08, 2, ROUND_SETPOINTS);
		return __vector_hx_twi;
	case P_TWI_REP_START:
		twi_at(0x10, 2, ROUND_SETPOINTS);
		twi_reading = 1;
		return __vector_hx_twi;
	case P_TWI_MT_SLA_ACK:
		twi_at(0x18, 2, ROUND_SETPOINTS);
		return __vector_hx_twi;
	case P_TWI_MT_DATA_ACK:
		twi_at(0x28, 0, ROUND_PARAMS);
		twi_tx_pos = 3;
		return __vector_hx_twi;
	case P_TWI_MT_DATA_ACK_READ:
		twi_at(0x28, 2, ROUND_SETPOINTS);
		twi_tx_pos = 1;
		return __vector_hx_twi;
	case P_TWI_MT_SLA_NACK_NEXT:
	case P_TWI_MT_SLA_NACK_STOP:
		twi_at(0x20, path == P_TWI_MT_SLA_NACK_STOP ? 5u : 2u, ROUND_SETPOINTS);
		return __vector_hx_twi;
	case P_TWI_MT_DATA_NACK_NEXT:
	case P_TWI_MT_DATA_NACK_STOP:
		twi_at(0x30, path == P_TWI_MT_DATA_NACK_STOP ? 5u : 2u, ROUND_SETPOINTS);
		return __vector_hx_twi;
	case P_TWI_MR_SLA_NACK_NEXT:
	case P_TWI_MR_SLA_NACK_STOP:
		twi_at(0x48, path == P_TWI_MR_SLA_NACK_STOP ? 5u : 2u, ROUND_SETPOINTS);
		return __vector_hx_twi;
	case P_TWI_MR_SLA_ACK:
		twi_at(0x40, 2, ROUND_SETPOINTS);
		return __vector_hx_twi;
	case P_TWI_MR_DATA_ACK:
		/* arg bit 0: the next byte is the last (NACK it); bit 1: a parameter read */
		twi_at(0x50, 2, arg & 2u ? ROUND_PARAM_READ : ROUND_SETPOINTS);
		twi_rx_pos = (uint8_t)((arg & 1u) * (arg & 2u ? PARAM_READ_BYTES - 2u : 1u));
		hx_reg_TWDR = 77;
		return __vector_hx_twi;
	case P_TWI_MR_DATA_NACK_NEXT:
	case P_TWI_MR_DATA_NACK_STOP:
		twi_at(0x58, path == P_TWI_MR_DATA_NACK_STOP ? 5u : 2u, ROUND_SETPOINTS);
		twi_rx_pos = 2;
		hx_reg_TWDR = 77;
		return __vector_hx_twi;
	case P_TWI_MR_DATA_NACK_STOP_PARAMS:
		twi_at(0x58, 3, ROUND_PARAMS);
		twi_rx_pos = 2;
		hx_reg_TWDR = 77;
		return __vector_hx_twi;
	case P_TWI_MR_DATA_NACK_STOP_PARAM_READ:
		twi_at(0x58, 3, ROUND_PARAM_READ);
		twi_rx[0] = 30, twi_rx[1] = 80, twi_rx[2] = 200, twi_rx[3] = 0;
		twi_rx_pos = PARAM_READ_BYTES - 1u;
		hx_reg_TWDR = 54; /* (30 + 80 + 200 + 0) & 0xFF: the checksum */
		return __vector_hx_twi;
	case P_TWI_ARB_LOST:
		twi_at(0x38, 2, ROUND_SETPOINTS);
		return __vector_hx_twi;
	case P_TWI_BUS_ERROR:
		twi_at(0x00, 2, ROUND_SETPOINTS);
		return __vector_hx_twi;
	case P_T3:
		t3_at(arg, 0, 0, 0);
		return __vector_hx_timer3;
	case P_T3_OVERRUN:
		t3_at(arg, 0, 0, 1);
		return __vector_hx_timer3;
	case P_T3_IND:
		t3_at(arg, 1, 0, 0);
		return __vector_hx_timer3;
	case P_T3_IND_BEEP:
		t3_at(arg, 1, 2, 0);
		return __vector_hx_timer3;
	case P_T3_IND_OVERRUN:
		t3_at(arg, 1, 0, 1);
		return __vector_hx_timer3;
	case P_T3_IND_BEEP_OVERRUN:
		t3_at(arg, 1, 2, 1);
		return __vector_hx_timer3;
	case P_STEP2_IDLE:
		sbus_flagged = 0;
		rc_receiver = RECEIVER_SBUS;
		before = sbus_frames;
		return hx_step2;
	case P_STEP2_SBUS:
		sbus_frame_at(arg, 0);
		return hx_step2;
	case P_STEP2_SBUS_LOST:
		sbus_frame_at(arg, SBUS_FLAG_FRAME_LOST);
		before = sbus_lost_frames;
		return hx_step2;
	case P_STEP2_PPM:
		sbus_flagged = 0;
		rc_receiver = RECEIVER_PPM;
		ppm_count = (uint8_t)arg;
		ppm_seen = (uint8_t)(ppm_frames - 1u);
		for (uint8_t c = 0; c < N_RC; c++)
			ppm_channels[c] = (uint16_t)(2000u + 233u * c); /* 0.8 .. 2.2 ms */
		return hx_step2;
	case P_STEP3:
		for (uint8_t ch = 0; ch < N_ADC; ch++)
			adc_sums[ch] = (uint16_t)(arg + 311u * ch) % 12277u;
		return hx_step3;
	case P_LOAD_PERMILLE:
		isr_cycles_frame = (uint32_t)arg * 4u;
		return hx_load_permille;
	case P_STEP3_CRITICAL:
		return hx_step3_critical;
	case P_STEP1_IDLE:
		/* arg 0: a debug subscription and a motor test that both lapse; 1: neither */
		ms = 20000;
		rx_tail = rx_committed;
		debug_interval_ms = 10;
		debug_last_request = arg ? 19000u : 15000u;
		motor_test_active = 1;
		motor_test_since = arg ? 19900u : 19000u;
		mode = MODE_INHIBITED;
		in_air = 0;
		return hx_step1_idle;
	case P_STEP8_IDLE:
		/* arg 0: DebugOut due but the next-frame slot full; 1: nothing due */
		ms = 20000;
		debug_interval_ms = 10;
		debug_deadline = arg ? 20005u : 19995u;
		debug_pending = 0;
		tx_next_len = arg ? 0u : 94u;
		n_answers = 0;
		return hx_step8_idle;
	case P_STEP4: {
		/* arg: bits 0-3 the scene (below), bits 4-15 a time offset */
		uint8_t scene = (uint8_t)(arg & 15u);
		uint16_t t = (uint16_t)(arg >> 4);
		ms = (uint16_t)(30000u + t);
		rc_have_frame = scene != 3u && scene != 4u; /* 3, 4: R/C lost */
		rc_last_frame_ms = ms;
		memset(rc_channels, 0, sizeof(rc_channels));
		/* throttle 0 (0: the start command, 8: on the ground for the take-off) or 700 */
		rc_channels[st_ch_throttle] = scene == 0 || scene == 8u ? -1000 : 400;
		rc_channels[st_ch_yaw] = scene == 0 ? -1000 : 0; /* start command */
		rc_channels[st_ch_pos_hold] = (int16_t)(t & 1u ? 1000 : -1000);
		m_cmd = scene == 0 ? CMD_START : CMD_NONE;
		cmd_since = (uint16_t)(ms - 2000u); /* held long enough */
		mode = scene == 0 ? MODE_INHIBITED : scene == 5 ? MODE_STOPPING : MODE_RUNNING;
		mode_since = (uint16_t)(ms - 3000u);
		in_air = scene != 0 && scene != 5 && scene != 8u && scene != 14u;
		air_since = ground_since = (uint16_t)(ms - 2500u);
		if (scene == 8u)
			air_since = ms; /* the throttle has not lifted it */
		failsafe = scene == 4u;
		failsafe_since = (uint16_t)(ms - (scene == 4u ? 25000u : 0u));
		/* 2, 6, 7: below the warning and the limit (3 x 4,000 mV) */
		battery_mv = scene == 2u || scene == 6u || scene == 7u ? 12000u : 16000u;
		batt_low_pending = scene == 6u || scene == 7u;
		batt_since = (uint16_t)(ms - 1500u);
		battery_limit = scene == 12u || scene == 13u;
		limit_landed = 0;
		blim_pending = scene == 7u;
		blim_since = (uint16_t)(ms - 1500u);
		/* vision flight: 8 take-off, 9 touchdown, 10 fallback starts sinking, 11 fallback
		 * touchdown, 12 battery-limit descent under vision, 13 battery-limit touchdown
		 * without vision, 14 pilot takes over after a touchdown, 15 vision hover */
		vis_have = scene == 8u || scene == 9u || scene == 12u || scene == 15u;
		vis_ms = (uint16_t)(ms - 10u);
		vis_flags = scene == 8u ? (uint8_t)(1u | B_TAKEOFF) : scene == 9u ? (uint8_t)(3u | B_LAND) : 3u;
		vis_pos_d = -1000;
		vis_target_d = scene == 9u ? -700 : -1000;
		vis_vel_d = 0;
		law_alt_mm = 1000;
		vision_air = scene >= 9u && scene != 13u && scene != 14u;
		vision_landed = scene == 14u;
		pilot_low = scene == 14u;
		vision_fallback = 0;
		fallback_sinking = scene == 11u;
		td_since = (uint16_t)(ms - 400u);
		lost_since = (uint16_t)(ms - 6000u);
		fb_since = (uint16_t)(ms - 2000u);
		fb_alt = 1050; /* fell 50 mm in the window: stalled */
		touchdowns = 0;
		blim_tracking = scene == 12u || scene == 13u;
		blim_d_valid = scene == 12u;
		blim_d_mm = -1000;
		blim_target_since = (uint16_t)(ms - 100u);
		blim_win_since = (uint16_t)(ms - 2000u);
		blim_win_alt = 1050;
		blim_windows = scene == 13u ? 1u : 0u;
		before = transitions;
		return hx_step4;
	}
	case P_LOAD_PERMILLE_CRITICAL:
		isr_cycles_frame = 12345;
		return hx_load_permille_critical;
	case P_ACCOUNTING:
		start_frame = 1000;
		frames = 1001;
		start_tcnt = 5000;
		hx_reg_TCNT3 = arg % 19531u; /* elapsed: one frame +- */
		loop_max_us = arg & 1u ? 0 : 0xFFFFFFFFUL;
		loop_busy = 1;
		before = (uint16_t)loops;
		return hx_step_accounting;
	case P_STEP7_START:
	case P_STEP7_BUSY:
		busy = path == P_STEP7_BUSY;
		present = ALL_MOTORS;
		answered = (uint8_t)arg;
		missing = 0;
		before = skipped;
		return hx_step7;
	default:
		return 0;
	}
}

uint8_t hx_check(uint8_t path, uint16_t arg)
{
	switch (path) {
	case P_EMPTY:
		return 1;
	case P_T2_TICK:
		return t2_ticks == 4 && ms == before;
	case P_T2_MS:
		return t2_ticks == 0 && ms == (uint16_t)(before + 1u);
	case P_ADC_HIGH:
	case P_ADC_LOW:
		return ring_pos[schedule[sched_pos - 1u]] == 1 && adc_refreshes == before;
	case P_ADC_HIGH_WRAP:
	case P_ADC_LOW_WRAP:
		return ring_pos[schedule[sched_pos - 1u]] == 0 && adc_refreshes == before;
	case P_ADC_REFRESH:
		return sched_pos == 0 && adc_refreshes == (uint8_t)(before + 1u);
	case P_ADC_HIGH_SKIP:
		return adc_trigger == 1488 && adc_missed == (uint16_t)(before + 1u) &&
		       hx_reg_OCR1B == 1488;
	case P_RX_DATA:
		return rx_head == 101 && rx_in_frame && rx_frame_len == 11;
	case P_RX_START:
		return rx_head == 101 && rx_frame_start == 100 && rx_frame_len == 1;
	case P_RX_RESTART:
		return rx_frame_start == 90 && rx_head == 91 && rx_frame_len == 1;
	case P_RX_EOF:
		return !rx_in_frame && rx_committed == 101 && rx_ring[90] == 11;
	case P_RX_GARBAGE:
	case P_RX_OVERFLOW:
	case P_RX_OVERLONG: {
		uint16_t now = (uint16_t)(rx_frames + rx_garbage + rx_truncated + rx_overlong + rx_overflow);
		return now == (uint16_t)(before + 1u) && rx_head == (path == P_RX_GARBAGE ? 100 : 90);
	}
	case P_UDRE_BYTE:
		return tx_pos == 51 && tx_frames == before;
	case P_UDRE_NEXT:
		return tx_pos == 1 && tx_frame == tx_buf_b && tx_frames == (uint16_t)(before + 1u);
	case P_UDRE_STOP:
		return !tx_active && !(hx_reg_UCSR0B & _BV(UDRIE0));
	case P_RX1_BYTE:
		return sbus_pos == 11 && !sbus_bad;
	case P_RX1_GAP:
		return sbus_pos == 1;
	case P_RX1_ERROR:
		return sbus_pos == 11 && sbus_bad;
	case P_RX1_FRAME:
		return sbus_flagged && sbus_errors == before;
	case P_RX1_BAD:
		return !sbus_flagged && sbus_errors == (uint16_t)(before + 1u);
	case P_RX1_FULL:
		return sbus_pos == SBUS_FRAME_BYTES && !sbus_flagged && sbus_errors == before;
	case P_CAPT_CHANNEL:
		return ppm_index == 4;
	case P_CAPT_SYNC_FRAME:
		return ppm_index == 0 && ppm_count == arg && ppm_frames == (uint8_t)(before + 1u);
	case P_CAPT_SYNC_IDLE:
		return ppm_index == 0;
	case P_CAPT_ERROR:
		return ppm_index == 0xFF && ppm_errors == (uint16_t)(before + 1u);
	case P_CAPT_IGNORED:
		return ppm_index == 0xFF && (uint16_t)(ppm_frames + ppm_errors) == before;
	case P_TWI_START:
		return hx_reg_TWDR == 0x56 && hx_reg_TWCR == TWCR_GO;
	case P_TWI_REP_START:
		return hx_reg_TWDR == 0x57 && hx_reg_TWCR == TWCR_GO;
	case P_TWI_MT_SLA_ACK:
		return twi_tx_pos == 1 && hx_reg_TWCR == TWCR_GO;
	case P_TWI_MT_DATA_ACK:
		return twi_tx_pos == 4 && hx_reg_TWCR == TWCR_GO;
	case P_TWI_MT_DATA_ACK_READ:
		return twi_reading && hx_reg_TWCR == TWCR_START;
	case P_TWI_MT_SLA_NACK_NEXT:
	case P_TWI_MT_DATA_NACK_NEXT:
	case P_TWI_MR_SLA_NACK_NEXT:
	case P_TWI_MR_DATA_NACK_NEXT:
		return twi_motor == 3 && busy && hx_reg_TWCR == TWCR_START;
	case P_TWI_MT_SLA_NACK_STOP:
	case P_TWI_MT_DATA_NACK_STOP:
	case P_TWI_MR_SLA_NACK_STOP:
	case P_TWI_MR_DATA_NACK_STOP:
	case P_TWI_BUS_ERROR:
		return !busy && rounds == (uint16_t)(before + 1u) && hx_reg_TWCR == TWCR_STOP;
	case P_TWI_MR_DATA_NACK_STOP_PARAMS:
		return !busy && param_result == 0 && hx_reg_TWCR == TWCR_STOP;
	case P_TWI_MR_DATA_NACK_STOP_PARAM_READ:
		return !busy && param_result == 0 && param_read_ok && params_read[2] == 200 &&
		       hx_reg_TWCR == TWCR_STOP;
	case P_TWI_MR_SLA_ACK:
		return hx_reg_TWCR == TWCR_GO_ACK;
	case P_TWI_MR_DATA_ACK:
		return twi_rx_pos == (arg & 1u) * (arg & 2u ? PARAM_READ_BYTES - 2u : 1u) + 1u &&
		       hx_reg_TWCR == ((arg & 1u) ? TWCR_GO : TWCR_GO_ACK);
	case P_TWI_ARB_LOST:
		return twi_tx_pos == 0 && hx_reg_TWCR == TWCR_START;
	case P_T3:
	case P_T3_OVERRUN:
		return frame_flag && t3_div == 1 && overruns == (uint16_t)(before + (path == P_T3_OVERRUN));
	case P_T3_IND:
	case P_T3_IND_BEEP:
	case P_T3_IND_OVERRUN:
	case P_T3_IND_BEEP_OVERRUN: {
		uint8_t over = path == P_T3_IND_OVERRUN || path == P_T3_IND_BEEP_OVERRUN;
		return t3_div == 0 && ind_slot == (uint8_t)((arg + 1u) & 7u) &&
		       overruns == (uint16_t)(before + over);
	}
	case P_STEP2_IDLE:
		return sbus_frames == before;
	case P_STEP2_SBUS:
		return sbus_frames == (uint16_t)(before + 1u) && rc_channels[0] == sbus_channels[0];
	case P_STEP2_SBUS_LOST:
		return sbus_lost_frames == (uint16_t)(before + 1u);
	case P_STEP2_PPM:
		return ppm_seen == ppm_frames;
	case P_STEP3:
		return battery_mv == (uint16_t)((uint32_t)adc_sums[ADC_BATTERY] * 3u * BATTERY_MV_NUM /
						BATTERY_MV_DEN);
	case P_STEP7_START:
		return busy && hx_reg_TWCR == TWCR_START && new_missing == (uint8_t)(ALL_MOTORS & ~arg);
	case P_STEP7_BUSY:
		return skipped == (uint16_t)(before + 1u);
	case P_LOAD_PERMILLE:
		return isr_load_permille == (uint16_t)((uint32_t)arg * 4000UL / FRAME_CYCLES);
	case P_STEP3_CRITICAL:
		return crit_sums[ADC_BATTERY] == (uint16_t)(adc_sums[ADC_BATTERY] * 3u);
	case P_STEP1_IDLE:
		return arg ? motor_test_active && debug_interval_ms == 10
			   : !motor_test_active && debug_interval_ms == 0;
	case P_STEP8_IDLE:
		return arg ? !debug_pending && debug_deadline == 20005u
			   : debug_pending && debug_deadline == 20005u;
	case P_STEP4:
		switch (arg & 15u) {
		case 0: /* inhibited, start command held: starting */
			return mode == MODE_STARTING && transitions == (uint16_t)(before + 1u);
		case 1: /* running in the air, nothing to do */
			return mode == MODE_RUNNING && in_air && !failsafe && mode_throttle == 700;
		case 2: /* running, battery low for the first time: pending */
			return batt_low_pending && !low_battery;
		case 3: /* R/C lost in the air: failsafe descent */
			return failsafe && mode == MODE_RUNNING && mode_throttle == st_failsafe_throttle;
		case 4: /* failsafe descent too long: stopping */
			return mode == MODE_STOPPING && !in_air;
		case 5: /* stopping long enough: inhibited */
			return mode == MODE_INHIBITED;
		case 6: /* battery low for a second: warning (and the limit pending) */
			return low_battery && ind_buzzer == PATTERN_TWO_BEEPS && blim_pending &&
			       !battery_limit;
		case 7: /* in the air below the limit for a second: the limit latched */
			return low_battery && battery_limit && in_air;
		case 8: /* a 'b' take-off on the ground: airborne by vision */
			return in_air && vision_air;
		case 9: /* a stalled descent under a land request for 300 ms: touchdown */
			return vision_landed && !in_air && !vision_air && touchdowns == 1u;
		case 10: /* vision lost for 5 s in vision flight: the fallback sinks */
			return vision_fallback && fallback_sinking && in_air;
		case 11: /* the fallback's altitude stalled: touchdown */
			return vision_landed && !in_air && touchdowns == 1u;
		case 12: /* battery limit under vision: the target sank 25 mm in 100 ms */
			return battery_limit && blim_d_mm == -975 && blim_windows == 1u && !limit_landed;
		case 13: /* battery limit without vision, a second stalled window: landed */
			return limit_landed && !in_air;
		case 14: /* landed by vision, the pilot's throttle up again: takes over */
			return !vision_landed;
		case 15: /* vision hover: nothing changes */
			return vision_air && in_air && !vision_landed && !vision_fallback;
		default:
			return 0;
		}
	case P_LOAD_PERMILLE_CRITICAL:
		return crit_u32 == 12345;
	case P_ACCOUNTING:
		return !loop_busy && loops == (uint32_t)before + 1u &&
		       (arg & 1u ? loop_max_us == loop_us : loop_max_us == 0xFFFFFFFFUL);
	default:
		return 0;
	}
}
