/*
 * bricard_fingertips: three RP-C7.6-ST fingertip FSRs on an Arduino Nano (ATmega328P, 16 MHz).
 *
 * Each FSR runs from 5 V to an analog pin (A0, A1, A2) with BF_R_FIXED_OHM from the pin to
 * GND.  Timer1 ticks at the sample rate (CTC, 4 us resolution); its interrupt starts a chain
 * of six conversions driven by the ADC interrupt: per channel the first conversion after the
 * multiplexer switch is discarded (the 14 pF sample capacitor needs it with a 10 k source),
 * the second is kept.  loop() frames the three readings and queues the frame for the UART
 * only if it fits in the TX ring, so sampling never waits for the wire; a slot that cannot
 * be sampled or sent is dropped, counted, and flagged OVERRUN in the next frame sent.
 *
 * The wire format is firmware/PROTOCOL.md (sync, type, length, payload, CRC-16/CCITT-FALSE);
 * its Python twin is src/bricard_hand_driver/bricard_hand_driver/sensor/protocol.py and the
 * simulator (sim/sensor_board_sim.py) emits the same bytes.  Nothing here reads a clock that
 * depends on code timing: timestamps are the sum of the timer periods, so the output is a
 * function of the ADC values and of the command bytes only (simavr can be held to it).
 *
 * The section up to "AVR only" is plain C++ with no hardware access; the tests compile it on
 * the host and compare its bytes with the Python codec (test/firmware/test_sketch.py).
 */
#include <stdint.h>
#include <string.h>

/* ---- protocol constants (PROTOCOL.md) ---------------------------------------------------- */
#define BF_PROTOCOL_VERSION 1
#define BF_FW_MAJOR 0
#define BF_FW_MINOR 1
#define BF_FW_PATCH 0

#define BF_BAUD 1000000UL /* U2X, UBRR0 = 1: exactly 1 Mbaud at 16 MHz */
#define BF_SYNC0 0xA5
#define BF_SYNC1 0x5A

#define BF_T_SAMPLE 0x01
#define BF_T_BANNER 0x02
#define BF_T_INFO 0x03
#define BF_T_ACK 0x04
#define BF_CMD_SET_RATE 0x81
#define BF_CMD_IDENTIFY 0x82

#define BF_ACK_OK 0
#define BF_ACK_BAD_LENGTH 1
#define BF_ACK_BAD_VALUE 2
#define BF_ACK_UNKNOWN 3

#define BF_FLAG_OVERRUN 0x08 /* bits 0..2: channel 0..2 saturated */

#define BF_N_CHANNELS 3
#define BF_ADC_BITS 10
#define BF_ADC_SAT_COUNTS 1020
#define BF_VREF_MV 5000
#define BF_R_FIXED_OHM 10000UL /* the divider resistor; the host checks it against its config */

#define BF_DEFAULT_RATE_HZ 500
#define BF_MIN_RATE_HZ 10
#define BF_MAX_RATE_HZ 1000
#define BF_TIMER_TICKS_PER_S 250000UL /* 16 MHz / 64 */
#define BF_TIMER_TICK_US 4

#define BF_SAMPLE_LEN 13
#define BF_INFO_LEN 26
#define BF_ACK_LEN 8
#define BF_CMD_MAX_PAYLOAD 8
#define BF_MAX_FRAME (6 + BF_INFO_LEN)

/* ---- CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, MSB first ------------------------------ */
#if defined(__AVR__)
#include <util/crc16.h>
/* avr-libc's _crc_xmodem_update is the MSB-first 0x1021 update; _crc_ccitt_update is the
 * reflected (0x8408) variant and would NOT match CCITT-FALSE. */
static inline uint16_t bf_crc_update(uint16_t crc, uint8_t data) {
  return _crc_xmodem_update(crc, data);
}
#else
static inline uint16_t bf_crc_update(uint16_t crc, uint8_t data) {
  crc = (uint16_t)(crc ^ ((uint16_t)data << 8));
  for (uint8_t i = 0; i < 8; i++) {
    crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  }
  return crc;
}
#endif

static void bf_put_u16(uint8_t *p, uint16_t v) {
  p[0] = (uint8_t)v;
  p[1] = (uint8_t)(v >> 8);
}

static void bf_put_u32(uint8_t *p, uint32_t v) {
  p[0] = (uint8_t)v;
  p[1] = (uint8_t)(v >> 8);
  p[2] = (uint8_t)(v >> 16);
  p[3] = (uint8_t)(v >> 24);
}

/* Header and CRC around a payload already written at out + 4; returns the frame length. */
static uint8_t bf_finish(uint8_t *out, uint8_t type, uint8_t len) {
  out[0] = BF_SYNC0;
  out[1] = BF_SYNC1;
  out[2] = type;
  out[3] = len;
  uint16_t crc = 0xFFFF;
  for (uint8_t i = 2; i < (uint8_t)(4 + len); i++) crc = bf_crc_update(crc, out[i]);
  out[4 + len] = (uint8_t)(crc >> 8);
  out[5 + len] = (uint8_t)crc;
  return (uint8_t)(6 + len);
}

static uint8_t bf_encode_sample(uint8_t *out, uint16_t seq, uint32_t t_us,
                                const uint16_t *adc, uint8_t flags) {
  uint8_t *p = out + 4;
  bf_put_u16(p, seq);
  bf_put_u32(p + 2, t_us);
  for (uint8_t ch = 0; ch < BF_N_CHANNELS; ch++) bf_put_u16(p + 6 + 2 * ch, adc[ch]);
  p[12] = flags;
  return bf_finish(out, BF_T_SAMPLE, BF_SAMPLE_LEN);
}

static uint8_t bf_encode_info(uint8_t *out, uint8_t type, uint16_t rate_hz, uint32_t period_us,
                              uint16_t overruns, uint16_t rx_errors) {
  uint8_t *p = out + 4;
  p[0] = 'B';
  p[1] = 'H';
  p[2] = 'F';
  p[3] = 'T';
  p[4] = BF_PROTOCOL_VERSION;
  p[5] = BF_FW_MAJOR;
  p[6] = BF_FW_MINOR;
  p[7] = BF_FW_PATCH;
  p[8] = BF_N_CHANNELS;
  p[9] = BF_ADC_BITS;
  bf_put_u16(p + 10, BF_VREF_MV);
  bf_put_u32(p + 12, BF_R_FIXED_OHM);
  bf_put_u16(p + 16, rate_hz);
  bf_put_u32(p + 18, period_us);
  bf_put_u16(p + 22, overruns);
  bf_put_u16(p + 24, rx_errors);
  return bf_finish(out, type, BF_INFO_LEN);
}

static uint8_t bf_encode_ack(uint8_t *out, uint8_t command, uint8_t status, uint16_t rate_hz,
                             uint32_t period_us) {
  uint8_t *p = out + 4;
  p[0] = command;
  p[1] = status;
  bf_put_u16(p + 2, rate_hz);
  bf_put_u32(p + 4, period_us);
  return bf_finish(out, BF_T_ACK, BF_ACK_LEN);
}

static uint8_t bf_sample_flags(const uint16_t *adc, uint8_t overrun) {
  uint8_t flags = overrun ? BF_FLAG_OVERRUN : 0;
  for (uint8_t ch = 0; ch < BF_N_CHANNELS; ch++) {
    if (adc[ch] >= BF_ADC_SAT_COUNTS) flags |= (uint8_t)(1u << ch);
  }
  return flags;
}

/* Timer1 ticks per slot, rounded to nearest (the Python twin: protocol.period_ticks). */
static uint16_t bf_period_ticks(uint16_t rate_hz) {
  return (uint16_t)((BF_TIMER_TICKS_PER_S + rate_hz / 2) / rate_hz);
}

/* ---- command receiver: one byte at a time, garbage is skipped ----------------------------- */
enum { BF_RX_SYNC0, BF_RX_SYNC1, BF_RX_TYPE, BF_RX_LEN, BF_RX_PAYLOAD, BF_RX_CRC_HI, BF_RX_CRC_LO };

typedef struct {
  uint8_t state;
  uint8_t type;
  uint8_t len;
  uint8_t idx;
  uint8_t crc_hi;
  uint8_t payload[BF_CMD_MAX_PAYLOAD];
  uint16_t errors; /* frames rejected (too long, bad CRC) since boot; wraps */
} bf_rx_t;

/* Returns 1 when rx holds a complete command with a valid CRC. */
static uint8_t bf_rx_feed(bf_rx_t *rx, uint8_t b) {
  switch (rx->state) {
    case BF_RX_SYNC0:
      if (b == BF_SYNC0) rx->state = BF_RX_SYNC1;
      return 0;
    case BF_RX_SYNC1:
      if (b == BF_SYNC1) {
        rx->state = BF_RX_TYPE;
      } else if (b != BF_SYNC0) {
        rx->state = BF_RX_SYNC0;
      }
      return 0;
    case BF_RX_TYPE:
      rx->type = b;
      rx->state = BF_RX_LEN;
      return 0;
    case BF_RX_LEN:
      if (b > BF_CMD_MAX_PAYLOAD) {
        rx->errors++;
        rx->state = BF_RX_SYNC0;
        return 0;
      }
      rx->len = b;
      rx->idx = 0;
      rx->state = b ? BF_RX_PAYLOAD : BF_RX_CRC_HI;
      return 0;
    case BF_RX_PAYLOAD:
      rx->payload[rx->idx++] = b;
      if (rx->idx == rx->len) rx->state = BF_RX_CRC_HI;
      return 0;
    case BF_RX_CRC_HI:
      rx->crc_hi = b;
      rx->state = BF_RX_CRC_LO;
      return 0;
    default: { /* BF_RX_CRC_LO */
      rx->state = BF_RX_SYNC0;
      uint16_t crc = bf_crc_update(bf_crc_update(0xFFFF, rx->type), rx->len);
      for (uint8_t i = 0; i < rx->len; i++) crc = bf_crc_update(crc, rx->payload[i]);
      if (crc == (uint16_t)(((uint16_t)rx->crc_hi << 8) | b)) return 1;
      rx->errors++;
      return 0;
    }
  }
}

typedef struct {
  uint16_t rate_hz;   /* configured rate */
  uint32_t period_us; /* its real period */
  uint16_t new_ticks; /* != 0: hand this period to the timer at the next slot */
} bf_config_t;

/* Executes the command in rx; writes the reply frame to out and returns its length. */
static uint8_t bf_handle_command(const bf_rx_t *rx, bf_config_t *cfg, uint16_t overruns,
                                 uint8_t *out) {
  switch (rx->type) {
    case BF_CMD_SET_RATE: {
      if (rx->len != 2) {
        return bf_encode_ack(out, rx->type, BF_ACK_BAD_LENGTH, cfg->rate_hz, cfg->period_us);
      }
      uint16_t rate = (uint16_t)(rx->payload[0] | ((uint16_t)rx->payload[1] << 8));
      if (rate < BF_MIN_RATE_HZ || rate > BF_MAX_RATE_HZ) {
        return bf_encode_ack(out, rx->type, BF_ACK_BAD_VALUE, cfg->rate_hz, cfg->period_us);
      }
      uint16_t ticks = bf_period_ticks(rate);
      cfg->rate_hz = rate;
      cfg->period_us = (uint32_t)ticks * BF_TIMER_TICK_US;
      cfg->new_ticks = ticks;
      return bf_encode_ack(out, rx->type, BF_ACK_OK, cfg->rate_hz, cfg->period_us);
    }
    case BF_CMD_IDENTIFY:
      if (rx->len != 0) {
        return bf_encode_ack(out, rx->type, BF_ACK_BAD_LENGTH, cfg->rate_hz, cfg->period_us);
      }
      return bf_encode_info(out, BF_T_INFO, cfg->rate_hz, cfg->period_us, overruns, rx->errors);
    default:
      return bf_encode_ack(out, rx->type, BF_ACK_UNKNOWN, cfg->rate_hz, cfg->period_us);
  }
}

/* ---- AVR only ------------------------------------------------------------------------------ */
#if defined(__AVR__)
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#if F_CPU != 16000000UL
#error "the timer and baud arithmetic assume a 16 MHz Nano"
#endif

#define BF_ADMUX_BASE _BV(REFS0) /* AVcc reference (ratiometric with the dividers) */

/* shared with the interrupts */
static volatile uint32_t s_t_us;           /* board time of the latest slot */
static volatile uint32_t s_period_us;      /* period of the interval now running */
static volatile uint32_t s_next_period_us; /* != 0: a new period starts at the next slot */
static volatile uint16_t s_next_ocr;
static volatile uint16_t s_slot_seq; /* sequence number of the next slot */
static volatile uint8_t s_conv;      /* conversion index 0..5 of the running chain */
static volatile uint8_t s_adc_busy;
static volatile uint8_t s_ready; /* a finished sample waits for loop() */
static volatile uint16_t s_seq;
static volatile uint32_t s_t;
static volatile uint16_t s_adc[BF_N_CHANNELS];
static volatile uint8_t s_overrun;   /* a slot was dropped since the last frame sent */
static volatile uint16_t s_overruns; /* slots dropped since boot; wraps */

/* loop() only */
static bf_rx_t s_rx;
static bf_config_t s_cfg;
static uint8_t s_buf[BF_MAX_FRAME];

ISR(TIMER1_COMPA_vect) {
  s_t_us += s_period_us;
  if (s_next_period_us) { /* TCNT1 has just restarted from 0: safe to move OCR1A */
    OCR1A = s_next_ocr;
    s_period_us = s_next_period_us;
    s_next_period_us = 0;
  }
  uint16_t seq = s_slot_seq++;
  if (s_adc_busy || s_ready) { /* previous slot not finished or not yet framed */
    s_overrun = 1;
    s_overruns++;
    return;
  }
  s_seq = seq;
  s_t = s_t_us;
  s_conv = 0;
  s_adc_busy = 1;
  ADMUX = BF_ADMUX_BASE; /* channel 0 */
  ADCSRA |= _BV(ADSC);
}

ISR(ADC_vect) {
  uint16_t v = ADC;
  uint8_t c = s_conv;
  if (c & 1) { /* the second conversion of a channel: keep it */
    s_adc[c >> 1] = v;
    if (c == 2 * BF_N_CHANNELS - 1) {
      s_adc_busy = 0;
      s_ready = 1;
      return;
    }
    ADMUX = BF_ADMUX_BASE | (uint8_t)((c + 1) >> 1); /* next channel; its first is discarded */
  }
  s_conv = (uint8_t)(c + 1);
  ADCSRA |= _BV(ADSC);
}

void setup() {
  Serial.begin(BF_BAUD);
  uint16_t ticks = bf_period_ticks(BF_DEFAULT_RATE_HZ);
  s_cfg.rate_hz = BF_DEFAULT_RATE_HZ;
  s_cfg.period_us = (uint32_t)ticks * BF_TIMER_TICK_US;
  s_cfg.new_ticks = 0;
  s_period_us = s_cfg.period_us;

  DIDR0 = _BV(ADC0D) | _BV(ADC1D) | _BV(ADC2D); /* no digital input buffers on A0..A2 */
  ADMUX = BF_ADMUX_BASE;
  ADCSRB = 0;
  ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0); /* 125 kHz */

  uint8_t n = bf_encode_info(s_buf, BF_T_BANNER, s_cfg.rate_hz, s_cfg.period_us, 0, 0);
  Serial.write(s_buf, n);

  cli();
  TCCR1A = 0;
  TCCR1B = 0;
  TCNT1 = 0;
  OCR1A = (uint16_t)(ticks - 1);
  TIFR1 = _BV(OCF1A);
  TIMSK1 = _BV(OCIE1A);
  TCCR1B = _BV(WGM12) | _BV(CS11) | _BV(CS10); /* CTC on OCR1A, clk/64 */
  sei();
}

void loop() {
  int c;
  while ((c = Serial.read()) >= 0) {
    if (!bf_rx_feed(&s_rx, (uint8_t)c)) continue;
    uint16_t overruns;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { overruns = s_overruns; }
    uint8_t n = bf_handle_command(&s_rx, &s_cfg, overruns, s_buf);
    if (s_cfg.new_ticks) {
      ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        s_next_ocr = (uint16_t)(s_cfg.new_ticks - 1);
        s_next_period_us = s_cfg.period_us;
      }
      s_cfg.new_ticks = 0;
    }
    Serial.write(s_buf, n); /* replies are rare: waiting for TX room is acceptable */
  }

  if (s_ready) {
    uint16_t seq;
    uint32_t t;
    uint16_t adc[BF_N_CHANNELS];
    uint8_t overrun;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
      seq = s_seq;
      t = s_t;
      for (uint8_t ch = 0; ch < BF_N_CHANNELS; ch++) adc[ch] = s_adc[ch];
      overrun = s_overrun;
      s_overrun = 0;
      s_ready = 0;
    }
    uint8_t n = bf_encode_sample(s_buf, seq, t, adc, bf_sample_flags(adc, overrun));
    if (Serial.availableForWrite() >= n) {
      Serial.write(s_buf, n);
    } else { /* the wire is behind: drop this slot rather than stall sampling */
      ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        s_overrun = 1;
        s_overruns++;
      }
    }
  }
}
#endif /* __AVR__ */
