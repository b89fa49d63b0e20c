/*
 * harness.c -- flash-equivalence harness for the ATmega1284p on simavr.
 *
 * Information
 * -----------
 * Not the flight firmware: a test program that reads request frames over
 * USART0, runs one call of the code under test (a law step, an MK encode, a
 * batch of MK decoder bytes), times the call with TIMER1 at clk/1 and
 * answers with the call's outputs and its cycle count.
 *
 * Line: USART0 at UBRR0 = 0 with U2X0 (F_CPU / 8 = 2.5 Mbit/s, 8N1), the
 * fastest the USART does; the host side is emulator/testbed/avr/runner.py through
 * firmware/avr/runner/hexamac_simavr.c.
 *
 * Wire format (little endian), both directions:
 *     sync  kind  len_lo len_hi  payload[len]  sum
 * sync is 0xA5 for a request, 0x5A for a reply; sum makes the 8-bit sum of
 * kind, len and payload bytes plus sum equal to zero.  A reply's kind is the
 * status: 0 ok, else an HS_* error code.  Requests are described at
 * handle_request() below and in docs/flash_equivalence.md.
 *
 * Timing: TIMER1 counts CPU cycles (prescaler 1); its overflow interrupt
 * extends it to 32 bits.  The cost of starting and stopping the timer and of
 * each overflow interrupt is calibrated at start-up against
 * __builtin_avr_delay_cycles and subtracted, so a reported count is the
 * cycles of the call alone (argument set-up, call and return included).
 * During a timed call the only enabled interrupt is TIMER1_OVF.
 *
 * Waiting: the harness sleeps (idle mode, interrupts on) while no received
 * byte is waiting (RXCIE0 set) or while the transmit buffer is full (UDRIE0
 * set); each interrupt only wakes it.  The host runner treats "sleeping, no
 * byte left to deliver, UDRIE0 clear" as "waiting for the next request".
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdint.h>
#include <string.h>

#include "handlers.h"
#include "mk_codec.h"

#if HARNESS_HAVE_LAW
#include "adaptive.h"
#include "ftc.h"
#include "law.h"
#endif

#define SYNC_REQUEST ((uint8_t)0xA5)
#define SYNC_REPLY ((uint8_t)0x5A)
#define HARNESS_VERSION ((uint8_t)1)

#define REQ_MAX 2048u
#define REPLY_MAX 2560u
#define DECODER_BUF_MAX 1024u

/* reply status codes */
#define HS_OK ((uint8_t)0)
#define HS_BAD_SUM ((uint8_t)1)
#define HS_TOO_LONG ((uint8_t)2)
#define HS_UNKNOWN ((uint8_t)3)
#define HS_BAD_LENGTH ((uint8_t)4)
#define HS_BAD_ARGUMENT ((uint8_t)5)
#define HS_NO_LAW ((uint8_t)6)
#define HS_REPLY_FULL ((uint8_t)7)

static uint8_t req[REQ_MAX];
static uint8_t reply[REPLY_MAX];
static uint16_t reply_len;

/* ---- timing ------------------------------------------------------------ */

static volatile uint16_t t1_overflows;
static uint16_t t1_overhead;     /* cycles of an empty start/stop pair */
static uint16_t t1_ovf_cost;     /* cycles of one TIMER1_OVF interrupt */

ISR(TIMER1_OVF_vect)
{
	t1_overflows++;
}

static inline __attribute__((always_inline)) void timer_start(void)
{
	TCCR1B = 0;
	TCNT1 = 0;
	TIFR1 = _BV(TOV1);
	t1_overflows = 0;
	TCCR1B = _BV(CS10);
}

/* Raw elapsed cycles since timer_start (overhead not removed). */
static inline __attribute__((always_inline)) uint32_t timer_stop_raw(uint16_t *overflows)
{
	uint16_t low = TCNT1; /* read while running: simavr latches no count on stop */
	TCCR1B = 0;
	cli();
	uint16_t ovf = t1_overflows;
	if (TIFR1 & _BV(TOV1)) {
		ovf++;
		TIFR1 = _BV(TOV1);
	}
	sei();
	*overflows = ovf;
	return ((uint32_t)ovf << 16) + low;
}

static inline __attribute__((always_inline)) uint32_t timer_stop(void)
{
	uint16_t ovf;
	uint32_t raw = timer_stop_raw(&ovf);
	return raw - t1_overhead - (uint32_t)ovf * t1_ovf_cost;
}

#define CAL_LONG_CYCLES 100000UL /* one overflow, at least */

static void timer_calibrate(void)
{
	uint16_t ovf;
	timer_start();
	uint32_t empty = timer_stop_raw(&ovf);
	t1_overhead = (uint16_t)empty;
	timer_start();
	__builtin_avr_delay_cycles(CAL_LONG_CYCLES);
	uint32_t longer = timer_stop_raw(&ovf);
	t1_ovf_cost = (uint16_t)((longer - empty - CAL_LONG_CYCLES) / ovf);
}

/* ---- USART0 ------------------------------------------------------------ */

ISR(USART0_RX_vect)
{
	/* only wakes the main loop; the byte stays in UDR0 until it reads it */
	UCSR0B &= (uint8_t)~_BV(RXCIE0);
}

static void uart_init(void)
{
	UBRR0 = 0;
	UCSR0A = _BV(U2X0);
	UCSR0C = (uint8_t)(_BV(UCSZ01) | _BV(UCSZ00));
	UCSR0B = (uint8_t)(_BV(RXEN0) | _BV(TXEN0));
}

static uint8_t uart_get(void)
{
	for (;;) {
		cli();
		if (UCSR0A & _BV(RXC0)) {
			UCSR0B &= (uint8_t)~_BV(RXCIE0); /* no RX interrupt outside sleep */
			sei();
			uint8_t b = UDR0;
			(void)UCSR0A; /* status after the read: tells the host when all is taken */
			return b;
		}
		UCSR0B |= _BV(RXCIE0);
		sei();
		sleep_cpu(); /* executed before any interrupt: no lost wake-up */
	}
}

ISR(USART0_UDRE_vect)
{
	/* only wakes the main loop; it writes the next byte itself */
	UCSR0B &= (uint8_t)~_BV(UDRIE0);
}

static void uart_put(uint8_t b)
{
	for (;;) {
		cli();
		if (UCSR0A & _BV(UDRE0)) {
			sei();
			UDR0 = b;
			return;
		}
		UCSR0B |= _BV(UDRIE0);
		sei();
		sleep_cpu(); /* the host runner sees UDRIE0 set: a reply is under way */
	}
}

static void send_reply(uint8_t status)
{
	uint8_t sum = status;
	uart_put(SYNC_REPLY);
	uart_put(status);
	uart_put((uint8_t)reply_len);
	uart_put((uint8_t)(reply_len >> 8));
	sum = (uint8_t)(sum + (uint8_t)reply_len + (uint8_t)(reply_len >> 8));
	for (uint16_t i = 0; i < reply_len; i++) {
		uart_put(reply[i]);
		sum = (uint8_t)(sum + reply[i]);
	}
	uart_put((uint8_t)(0u - sum));
}

static void put_u8(uint8_t v)
{
	reply[reply_len++] = v;
}

static void put_u16(uint16_t v)
{
	put_u8((uint8_t)v);
	put_u8((uint8_t)(v >> 8));
}

static void put_u32(uint32_t v)
{
	put_u16((uint16_t)v);
	put_u16((uint16_t)(v >> 16));
}

static void put_bytes(const void *p, uint16_t n)
{
	memcpy(reply + reply_len, p, n);
	reply_len = (uint16_t)(reply_len + n);
}

/* ---- law --------------------------------------------------------------- */

#if HARNESS_HAVE_LAW
static law_inputs_t law_in;
static law_state_t law_state;
static law_outputs_t law_out;

static uint8_t law_run(void)
{
	timer_start();
	law_step(&law_in, &law_state, &law_out);
	uint32_t cycles = timer_stop();
	put_bytes(&law_out, (uint16_t)sizeof(law_out));
	put_bytes(&law_state, (uint16_t)sizeof(law_state));
	put_u32(cycles);
	return HS_OK;
}

static adaptive_inputs_t ada_in;
static adaptive_state_t ada_state;
static adaptive_outputs_t ada_out;

static uint8_t adaptive_run(void)
{
	timer_start();
	adaptive_step(&ada_in, &ada_state, &ada_out);
	uint32_t cycles = timer_stop();
	put_bytes(&ada_out, (uint16_t)sizeof(ada_out));
	put_bytes(&ada_state, (uint16_t)sizeof(ada_state));
	put_u32(cycles);
	return HS_OK;
}

/* the FlightCtrl glue (ftc.c) and the whole adaptive part of step 6 */
static ftc_inputs_t ftc_in;
static ftc_state_t ftc_st;

static uint8_t ftc_frame_run(void)
{
	timer_start();
	ftc_frame(&ftc_in, &ftc_st, &ada_in);
	uint32_t cycles = timer_stop();
	put_bytes(&ada_in, (uint16_t)sizeof(ada_in));
	put_bytes(&ftc_st, (uint16_t)sizeof(ftc_st));
	put_u32(cycles);
	return HS_OK;
}

static uint8_t ftc_publish_run(void)
{
	timer_start();
	ftc_publish(&ada_out, &law_state, &ftc_st);
	uint32_t cycles = timer_stop();
	put_bytes(&law_state, (uint16_t)sizeof(law_state));
	put_bytes(&ftc_st, (uint16_t)sizeof(ftc_st));
	put_u32(cycles);
	return HS_OK;
}

/* step 6's adaptive part as the firmware runs it, on the kept glue and unit states */
static uint8_t ftc_pipeline_run(void)
{
	timer_start();
	ftc_frame(&ftc_in, &ftc_st, &ada_in);
	uint32_t c_frame = timer_stop();
	timer_start();
	adaptive_step(&ada_in, &ada_state, &ada_out);
	uint32_t c_unit = timer_stop();
	timer_start();
	ftc_publish(&ada_out, &law_state, &ftc_st);
	uint32_t c_publish = timer_stop();
	put_bytes(&ada_in, (uint16_t)sizeof(ada_in));
	put_bytes(&ada_out, (uint16_t)sizeof(ada_out));
	put_bytes(&law_state, (uint16_t)sizeof(law_state));
	put_bytes(&ftc_st, (uint16_t)sizeof(ftc_st));
	put_bytes(&ada_state, (uint16_t)sizeof(ada_state));
	put_u32(c_frame);
	put_u32(c_unit);
	put_u32(c_publish);
	return HS_OK;
}
#endif

/* ---- MK codec ---------------------------------------------------------- */

static mk_decoder_t decoder;
static uint8_t decoder_buf[DECODER_BUF_MAX];

static void put_counters(const mk_counters_t *c)
{
	put_u32(c->frames);
	put_u32(c->checksum_errors);
	put_u32(c->overlong);
	put_u32(c->malformed);
	put_u32(c->truncated);
	put_u32(c->garbage_bytes);
	put_u32(c->bytes);
}

/* ---- requests ---------------------------------------------------------- */

/*
 * 'I'  info            -> u8 version, u8 have_law, u16 sizeof law_inputs_t,
 *                         u16 sizeof law_state_t, u16 sizeof law_outputs_t,
 *                         u16 timer overhead, u16 overflow-interrupt cost,
 *                         u16 REQ_MAX, u16 DECODER_BUF_MAX
 * 'T'  u8 which        -> u32 cycles of __builtin_avr_delay_cycles(N) for
 *                         N = 1000, 100000, 300000 (which = 0, 1, 2)
 * 'L'  inputs, state   -> outputs, new state, u32 cycles (state is kept)
 * 'C'  inputs          -> outputs, new state, u32 cycles (kept state)
 * 'k'  u8 pct[LAW_GAINS_N] -> law_gains_t (the table now), u32 cycles of
 *                         law_set_gains (HS_BAD_ARGUMENT: a pct over 200, table kept)
 * 'a'  adaptive info    -> u16 sizeof adaptive_inputs_t, u16 sizeof
 *                         adaptive_state_t, u16 sizeof adaptive_outputs_t
 * 'A'  inputs, state   -> adaptive outputs, new state, u32 cycles (kept)
 * 'B'  inputs          -> adaptive outputs, new state, u32 cycles (kept state)
 * 'Q'  u32 v           -> u16 r, u8 e, u32 cycles of adaptive_recip_norm(v)
 * 'p'  u16 gamma_q8, eps_ru, lambda_min_q14, lambda_max_q14, abandon_q14 (the
 *                         settings' adaptive fields) -> the table adaptive_set_table
 *                         made of them (adaptive_table_t, kept for every later
 *                         adaptive_step), u32 cycles
 * 'g'  glue info       -> u16 sizeof ftc_inputs_t, ftc_state_t, adaptive_inputs_t,
 *                         adaptive_outputs_t, adaptive_state_t, law_state_t
 * 'G'  ftc inputs, ftc state -> adaptive inputs, new ftc state, u32 cycles of
 *                         ftc_frame (the ftc state is kept)
 * 'K'  ftc inputs      -> the same from the kept ftc state
 * 'P'  adaptive outputs, law state, ftc state -> law state, ftc state, u32 cycles
 *                         of ftc_publish
 * 'w'  ftc state, adaptive state -> nothing (both kept for 'W')
 * 'W'  ftc inputs, law state -> adaptive inputs, adaptive outputs, law state,
 *                         ftc state, adaptive state, u32 cycles of ftc_frame,
 *                         adaptive_step, ftc_publish (the states are kept)
 * 'E'  u8 addr, u8 cmd, u8 checksum, payload
 *                      -> u32 cycles, frame bytes (HS_BAD_ARGUMENT if rejected)
 * 'R'  u8 checksum, u16 max_frame_bytes -> nothing (decoder reset, counters 0)
 * 'H'  u8 path, u16 arg -> u32 cycles of one handler path or main-loop step
 *                         (handlers.c hx_prepare; called through a pointer:
 *                         icall and reti/ret included), u8 1 if it took that
 *                         path (HS_BAD_ARGUMENT: no such path)
 * 'F'  bytes           -> u32 cycles of feeding all bytes, u16 frame count,
 *                         per frame u8 addr, u8 cmd, u16 n, payload[n];
 *                         then the 7 u32 counters of mk_counters_t
 */
static uint8_t handle_request(uint8_t kind, uint16_t len)
{
	reply_len = 0;
	switch (kind) {
	case 'I':
		put_u8(HARNESS_VERSION);
#if HARNESS_HAVE_LAW
		put_u8(1);
		put_u16((uint16_t)sizeof(law_inputs_t));
		put_u16((uint16_t)sizeof(law_state_t));
		put_u16((uint16_t)sizeof(law_outputs_t));
#else
		put_u8(0);
		put_u16(0);
		put_u16(0);
		put_u16(0);
#endif
		put_u16(t1_overhead);
		put_u16(t1_ovf_cost);
		put_u16(REQ_MAX);
		put_u16(DECODER_BUF_MAX);
		return HS_OK;
	case 'T': {
		if (len != 1)
			return HS_BAD_LENGTH;
		uint32_t cycles;
		if (req[0] == 0) {
			timer_start();
			__builtin_avr_delay_cycles(1000UL);
			cycles = timer_stop();
		} else if (req[0] == 1) {
			timer_start();
			__builtin_avr_delay_cycles(100000UL);
			cycles = timer_stop();
		} else if (req[0] == 2) {
			timer_start();
			__builtin_avr_delay_cycles(300000UL);
			cycles = timer_stop();
		} else {
			return HS_BAD_ARGUMENT;
		}
		put_u32(cycles);
		return HS_OK;
	}
#if HARNESS_HAVE_LAW
	case 'L':
		if (len != sizeof(law_inputs_t) + sizeof(law_state_t))
			return HS_BAD_LENGTH;
		memcpy(&law_in, req, sizeof(law_inputs_t));
		memcpy(&law_state, req + sizeof(law_inputs_t), sizeof(law_state_t));
		return law_run();
	case 'C':
		if (len != sizeof(law_inputs_t))
			return HS_BAD_LENGTH;
		memcpy(&law_in, req, sizeof(law_inputs_t));
		return law_run();
	case 'k': {
		if (len != LAW_GAINS_N)
			return HS_BAD_LENGTH;
		timer_start();
		int8_t rc = law_set_gains(req);
		uint32_t cycles = timer_stop();
		if (rc != 0)
			return HS_BAD_ARGUMENT;
		put_bytes(&law_gains, (uint16_t)sizeof(law_gains));
		put_u32(cycles);
		return HS_OK;
	}
	case 'a':
		put_u16((uint16_t)sizeof(adaptive_inputs_t));
		put_u16((uint16_t)sizeof(adaptive_state_t));
		put_u16((uint16_t)sizeof(adaptive_outputs_t));
		return HS_OK;
	case 'A':
		if (len != sizeof(adaptive_inputs_t) + sizeof(adaptive_state_t))
			return HS_BAD_LENGTH;
		memcpy(&ada_in, req, sizeof(adaptive_inputs_t));
		memcpy(&ada_state, req + sizeof(adaptive_inputs_t), sizeof(adaptive_state_t));
		return adaptive_run();
	case 'B':
		if (len != sizeof(adaptive_inputs_t))
			return HS_BAD_LENGTH;
		memcpy(&ada_in, req, sizeof(adaptive_inputs_t));
		return adaptive_run();
	case 'Q': {
		if (len != 4)
			return HS_BAD_LENGTH;
		uint32_t v;
		memcpy(&v, req, 4);
		if (v == 0 || v > 0x7FFFFFFFUL)
			return HS_BAD_ARGUMENT;
		uint8_t e;
		timer_start();
		uint16_t r = adaptive_recip_norm(v, &e);
		uint32_t cycles = timer_stop();
		put_u16(r);
		put_u8(e);
		put_u32(cycles);
		return HS_OK;
	}
	case 'p': {
		if (len != 10)
			return HS_BAD_LENGTH;
		uint16_t v[5];
		memcpy(v, req, 10);
		timer_start();
		adaptive_set_table(v[0], v[1], v[2], v[3], v[4]);
		uint32_t cycles = timer_stop();
		put_bytes(&ada_table, (uint16_t)sizeof(ada_table));
		put_u32(cycles);
		return HS_OK;
	}
	case 'g':
		put_u16((uint16_t)sizeof(ftc_inputs_t));
		put_u16((uint16_t)sizeof(ftc_state_t));
		put_u16((uint16_t)sizeof(adaptive_inputs_t));
		put_u16((uint16_t)sizeof(adaptive_outputs_t));
		put_u16((uint16_t)sizeof(adaptive_state_t));
		put_u16((uint16_t)sizeof(law_state_t));
		return HS_OK;
	case 'G':
		if (len != sizeof(ftc_inputs_t) + sizeof(ftc_state_t))
			return HS_BAD_LENGTH;
		memcpy(&ftc_in, req, sizeof(ftc_inputs_t));
		memcpy(&ftc_st, req + sizeof(ftc_inputs_t), sizeof(ftc_state_t));
		return ftc_frame_run();
	case 'K':
		if (len != sizeof(ftc_inputs_t))
			return HS_BAD_LENGTH;
		memcpy(&ftc_in, req, sizeof(ftc_inputs_t));
		return ftc_frame_run();
	case 'P':
		if (len != sizeof(adaptive_outputs_t) + sizeof(law_state_t) + sizeof(ftc_state_t))
			return HS_BAD_LENGTH;
		memcpy(&ada_out, req, sizeof(adaptive_outputs_t));
		memcpy(&law_state, req + sizeof(adaptive_outputs_t), sizeof(law_state_t));
		memcpy(&ftc_st, req + sizeof(adaptive_outputs_t) + sizeof(law_state_t),
		       sizeof(ftc_state_t));
		return ftc_publish_run();
	case 'w':
		if (len != sizeof(ftc_state_t) + sizeof(adaptive_state_t))
			return HS_BAD_LENGTH;
		memcpy(&ftc_st, req, sizeof(ftc_state_t));
		memcpy(&ada_state, req + sizeof(ftc_state_t), sizeof(adaptive_state_t));
		return HS_OK;
	case 'W':
		if (len != sizeof(ftc_inputs_t) + sizeof(law_state_t))
			return HS_BAD_LENGTH;
		memcpy(&ftc_in, req, sizeof(ftc_inputs_t));
		memcpy(&law_state, req + sizeof(ftc_inputs_t), sizeof(law_state_t));
		return ftc_pipeline_run();
#else
	case 'L':
	case 'C':
	case 'k':
	case 'a':
	case 'A':
	case 'B':
	case 'Q':
	case 'p':
	case 'g':
	case 'G':
	case 'K':
	case 'P':
	case 'w':
	case 'W':
		return HS_NO_LAW;
#endif
	case 'E': {
		if (len < 3)
			return HS_BAD_LENGTH;
		uint16_t n = (uint16_t)(len - 3u);
		timer_start();
		uint16_t flen = mk_encode(req[0], req[1], req + 3, n, req[2], reply + 4, REPLY_MAX - 4u);
		uint32_t cycles = timer_stop();
		if (flen == 0)
			return HS_BAD_ARGUMENT;
		put_u32(cycles);
		reply_len = (uint16_t)(reply_len + flen);
		return HS_OK;
	}
	case 'H': {
		if (len != 3)
			return HS_BAD_LENGTH;
		uint16_t arg = (uint16_t)(req[1] | ((uint16_t)req[2] << 8));
		hx_fn fn = hx_prepare(req[0], arg);
		if (fn == 0)
			return HS_BAD_ARGUMENT;
		timer_start();
		fn();
		uint32_t cycles = timer_stop();
		put_u32(cycles);
		put_u8(hx_check(req[0], arg));
		return HS_OK;
	}
	case 'R': {
		if (len != 3)
			return HS_BAD_LENGTH;
		uint16_t max = (uint16_t)(req[1] | ((uint16_t)req[2] << 8));
		if (max > DECODER_BUF_MAX || mk_decoder_init(&decoder, req[0], decoder_buf, max) != 0)
			return HS_BAD_ARGUMENT;
		return HS_OK;
	}
	case 'F': {
		if (decoder.buf == 0)
			return HS_BAD_ARGUMENT;
		uint32_t cycles = 0;
		uint16_t nframes = 0;
		reply_len = 6; /* cycles and frame count are filled in below */
		for (uint16_t i = 0; i < len; i++) {
			timer_start();
			uint8_t got = mk_decoder_feed(&decoder, req[i]);
			cycles += timer_stop();
			if (got) {
				if ((uint32_t)reply_len + 4u + decoder.payload_len + 28u > REPLY_MAX)
					return HS_REPLY_FULL;
				put_u8(decoder.address);
				put_u8(decoder.command);
				put_u16(decoder.payload_len);
				put_bytes(decoder.buf, decoder.payload_len);
				nframes++;
			}
		}
		put_counters(&decoder.counters);
		uint16_t end = reply_len;
		reply_len = 0;
		put_u32(cycles);
		put_u16(nframes);
		reply_len = end;
		return HS_OK;
	}
	default:
		return HS_UNKNOWN;
	}
}

int main(void)
{
	uart_init();
	TIMSK1 = _BV(TOIE1);
	set_sleep_mode(SLEEP_MODE_IDLE);
	sleep_enable();
	sei();
	timer_calibrate();
	while (UCSR0A & _BV(RXC0)) /* also tells the host the receiver is ready */
		(void)UDR0;

	for (;;) {
		if (uart_get() != SYNC_REQUEST)
			continue;
		uint8_t kind = uart_get();
		uint8_t lo = uart_get();
		uint8_t hi = uart_get();
		uint16_t len = (uint16_t)(lo | ((uint16_t)hi << 8));
		uint8_t sum = (uint8_t)(kind + lo + hi);
		uint8_t status = HS_OK;
		for (uint16_t i = 0; i < len; i++) {
			uint8_t b = uart_get();
			sum = (uint8_t)(sum + b);
			if (i < REQ_MAX)
				req[i] = b;
		}
		sum = (uint8_t)(sum + uart_get());
		reply_len = 0;
		if (len > REQ_MAX)
			status = HS_TOO_LONG;
		else if (sum != 0)
			status = HS_BAD_SUM;
		else
			status = handle_request(kind, len);
		if (status != HS_OK)
			reply_len = 0;
		send_reply(status);
	}
}
