/*
 * handlers.h -- C twins of the firmware's interrupt handlers and of main-loop
 * steps 2 (S.Bus decode), 3 (sensors), 4 (modes) and 7 (TWI start), for cycle measurement.
 *
 * Information
 * -----------
 * The flight firmware is Python (the units under firmware/); it declares what each of its
 * handler paths costs (firmware/costs.py). These functions are the same logic
 * written as avr-gcc would compile it for the FlightCtrl, so that the harness
 * (harness.c, request 'H') can time every path on simavr and the cost table
 * (firmware/cycle_costs_measured.py) can charge measured cycles.
 *
 * Each handler is a real interrupt handler (signal attribute: the prologue,
 * epilogue and reti of an ISR) whose name starts with __vector_hx_ so that it
 * is bound to no vector: the harness calls it directly and subtracts the call
 * and reti of an empty handler.
 *
 * Register stand-ins: the handlers read and write peripheral registers whose
 * simavr models cannot be put into an arbitrary state (TWSR status codes, the
 * ADC result) or would disturb the harness's own serial line (UDR0, UCSR0B).
 * HX_REG(name) therefore names a volatile SRAM byte or word (hx_reg_name)
 * instead of the register. Every register replaced is in the extended I/O
 * space (data address >= 0x60: UDR0 0xC6, UCSR0B 0xC1, UCSR1A 0xC8, UDR1 0xCE,
 * TWSR 0xB9, TWDR 0xBB, TWCR 0xBC, ADC 0x78, ADMUX 0x7C, OCR1B 0x8A, ICR1
 * 0x86, TCNT1 0x84, TCNT3 0x94), which avr-gcc reaches with lds/sts exactly as it reaches SRAM, 2
 * cycles each, so the stand-in changes no instruction and no cycle. Registers
 * of the low I/O space (TIFR1, PORTB, PORTC), reached with in/out, are the
 * real ones; writing them does not disturb the harness.
 */
#ifndef HEXAMAC_HANDLERS_H
#define HEXAMAC_HANDLERS_H

#include <stdint.h>

#define HX_REG(name) hx_reg_##name

extern volatile uint8_t hx_reg_UDR0, hx_reg_UCSR0B, hx_reg_UCSR1A, hx_reg_UDR1;
extern volatile uint8_t hx_reg_TWSR, hx_reg_TWDR, hx_reg_TWCR, hx_reg_ADMUX;
extern volatile uint16_t hx_reg_ADC, hx_reg_OCR1B, hx_reg_ICR1, hx_reg_TCNT1, hx_reg_TCNT3;

/* handlers (called by the harness; bound to no vector) */
void __vector_hx_timer2(void) __attribute__((signal, used));
void __vector_hx_adc(void) __attribute__((signal, used));
void __vector_hx_usart0_rx(void) __attribute__((signal, used));
void __vector_hx_usart0_udre(void) __attribute__((signal, used));
void __vector_hx_usart1_rx(void) __attribute__((signal, used));
void __vector_hx_timer1_capt(void) __attribute__((signal, used));
void __vector_hx_twi(void) __attribute__((signal, used));
void __vector_hx_timer3(void) __attribute__((signal, used));
void hx_empty_handler(void) __attribute__((naked, noinline));

/* main-loop steps (plain functions) */
void hx_step2(void);
void hx_step3(void);
void hx_step1_idle(void);
void hx_step4(void);
void hx_step8_idle(void);
void hx_step7(void);
void hx_load_permille(void);
void hx_step3_critical(void);
void hx_load_permille_critical(void);
void hx_step_accounting(void);

typedef void (*hx_fn)(void);

/*
 * hx_prepare: put the state in the one that makes path `path` run (`arg`: a
 * data value for paths whose cost depends on data) and return the function
 * to time (0: no such path). harness.c calls it through that pointer between
 * timer_start and timer_stop. hx_check: 1 if the call did what the path is
 * named for (so a table entry cannot silently time another path).
 * Path numbers are HX_PATH_* below; emulator/testbed/avr/handler_costs.py
 * names the same numbers.
 */
hx_fn hx_prepare(uint8_t path, uint16_t arg);
uint8_t hx_check(uint8_t path, uint16_t arg);

#endif
