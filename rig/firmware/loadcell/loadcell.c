/*
 * Load-cell DAQ firmware for an Arduino Uno (ATmega328P, 16 MHz) with an ADS1220 24-bit
 * ADC on SPI: speaks docs/daq-protocol.md, version 1.
 *
 * Sample clock: Timer1 in CTC mode divides the CPU clock to exactly RATE_HZ. Each compare
 * match sends the ADS1220 a START/SYNC command at a fixed timer count after the match (a
 * single-shot conversion, so the sampling instant is the Uno's clock, not the ADC's own
 * oscillator, and it does not jitter with other interrupts); the ADC's DRDY falling edge
 * (INT0) reads the 24-bit result, which goes out as one 11-byte frame. A conversion that is
 * still running at the next tick loses its sample: that sequence number is never sent (the
 * host sees a drop), as is a frame that finds the transmit buffer full.
 *
 * Commands (ASCII line, '\n' terminated, '\r' and surrounding blanks ignored):
 *   V  the version line      S  start streaming (seq restarts at 0)      X  stop streaming
 * Anything else is ignored without a reply: unknown letters, lines longer than
 * LINE_MAX - 1 bytes (discarded up to the next '\n'), binary garbage.
 *
 * Wiring (Uno pin -> ADS1220 pin): D13 SCK -> SCLK, D12 MISO <- DOUT/DRDY, D11 MOSI -> DIN,
 * D10 -> CS, D2 <- DRDY, 5V -> AVDD, DVDD, REFP0 and the bridge's E+, GND -> AVSS, DGND,
 * REFN0 and E-; bridge S+ -> AIN0, S- -> AIN1 (README, "Load-cell DAQ firmware").
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdint.h>
#include <util/delay.h>

#ifndef FW_VERSION
#define FW_VERSION "1.0.0"
#endif
#ifndef FW_BUILD
#define FW_BUILD "unknown"
#endif
#ifndef DEVICE_ID
#define DEVICE_ID "LC-0001"
#endif
#ifndef BAUD
#define BAUD 230400UL
#endif
#define RATE_HZ 1000 /* the protocol's rate_hz; Timer1 divides F_CPU to it exactly */
#define PROTOCOL_VERSION "1"

#define STR_(x) #x
#define STR(x) STR_(x)

/* --- frame format (docs/daq-protocol.md) ------------------------------------------- */
#define SYNC0 0xA5
#define SYNC1 0x5A
#define TYPE_SAMPLE 0x01
#define FRAME_LEN 11

/* CRC-8/SMBUS (poly 0x07, init 0, no reflection, no final xor), table built at boot. */
static uint8_t crc8_table[256];

static void crc8_init(void) {
    for (uint16_t i = 0; i < 256; i++) {
        uint8_t c = (uint8_t)i;
        for (uint8_t k = 0; k < 8; k++) c = (c & 0x80) ? (uint8_t)((c << 1) ^ 0x07) : (uint8_t)(c << 1);
        crc8_table[i] = c;
    }
}

/* --- ADS1220 (TI SBAS501) ------------------------------------------------------------ */
#define ADS_RESET 0x06
#define ADS_START 0x08
#define ADS_RREG(reg, n) (0x20 | ((reg) << 2) | ((n) - 1))
#define ADS_WREG(reg, n) (0x40 | ((reg) << 2) | ((n) - 1))
/* reg0: MUX = AIN0-AIN1, gain 128, PGA on.  reg1: 2000 SPS turbo, single-shot.
 * reg2: reference REFP0-REFN0 (the bridge excitation: ratiometric), no 50/60 Hz filter.
 * reg3: DRDY on its own pin only. */
static const uint8_t ads_config[4] = {0x0E, 0xD0, 0x40, 0x00};

#define CS_PORT PORTB
#define CS_BIT PB2   /* D10 */
#define DRDY_PIN PIND
#define DRDY_BIT PD2 /* D2 = INT0 */

/* --- buffers ----------------------------------------------------------------------- */
#define TX_SIZE 256 /* power of two: uint8_t indices wrap by themselves */
#define RX_SIZE 64
#define LINE_MAX 16

static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail; /* head: next write (producers), tail: UART */
static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;

static volatile uint8_t streaming;
static volatile uint8_t converting;   /* a START was sent, DRDY not yet seen */
static volatile uint32_t next_seq;    /* sequence number of the next tick */
static volatile uint32_t pending_seq; /* sequence number of the conversion running */
static volatile uint8_t line_busy;    /* main is copying a text line into tx_buf */
static uint8_t held[FRAME_LEN];       /* a frame that came while it did: sent after the line */
static volatile uint8_t held_n;
static uint8_t adc_ok;

static inline uint8_t tx_free(void) { return (uint8_t)(TX_SIZE - 1 - (uint8_t)(tx_head - tx_tail)); }

/* One producer at a time: the DRDY ISR, or the main loop while line_busy diverts it. */
static void tx_put_unlocked(const uint8_t *p, uint8_t n) {
    uint8_t h = tx_head;
    while (n--) {
        tx_buf[h] = *p++;
        h = (uint8_t)(h + 1);
    }
    tx_head = h;
    UCSR0B |= _BV(UDRIE0);
}

ISR(USART_UDRE_vect) {
    if (tx_tail == tx_head) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)(tx_tail + 1);
}

ISR(USART_RX_vect) {
    uint8_t c = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1) % RX_SIZE);
    if (next != rx_tail) { /* a full buffer drops the byte: the line is then ignored */
        rx_buf[rx_head] = c;
        rx_head = next;
    }
}

static uint8_t spi(uint8_t b) {
    SPDR = b;
    while (!(SPSR & _BV(SPIF))) {
    }
    return SPDR;
}

static inline void cs_low(void) { CS_PORT &= (uint8_t)~_BV(CS_BIT); }
static inline void cs_high(void) { CS_PORT |= _BV(CS_BIT); }

/* The sample clock: one single-shot conversion per tick. The START goes out at a fixed
 * count after the tick, whatever delayed this interrupt (another ISR running, a short
 * cli() in the main loop), so the sampling instant does not jitter with the UART. */
#define START_AT_CYCLES 320 /* 20 us: longer than any ISR or cli() section here */
ISR(TIMER1_COMPA_vect) {
    if (!streaming) return;
    while (TCNT1 < START_AT_CYCLES) {
    }
    cs_low();
    spi(ADS_START);
    cs_high();
    /* A conversion still running was restarted by this START: its sample is lost. */
    pending_seq = next_seq++;
    converting = 1;
}

/* DRDY fell: the conversion is done; read 24 bits and send the frame. */
ISR(INT0_vect) {
    if (!converting) return;
    converting = 0;
    cs_low();
    uint8_t b2 = spi(0x00), b1 = spi(0x00), b0 = spi(0x00); /* MSB first */
    cs_high();
    if (!streaming) return;
    uint32_t seq = pending_seq;
    uint8_t f[FRAME_LEN] = {SYNC0, SYNC1, TYPE_SAMPLE, (uint8_t)seq, (uint8_t)(seq >> 8),
                            (uint8_t)(seq >> 16), (uint8_t)(seq >> 24), b0, b1, b2, 0};
    uint8_t c = 0;
    for (uint8_t i = 2; i < FRAME_LEN - 1; i++) c = crc8_table[c ^ f[i]];
    f[FRAME_LEN - 1] = c;
    if (line_busy) { /* a text line is going in: this frame follows it */
        if (!held_n) {
            for (uint8_t i = 0; i < FRAME_LEN; i++) held[i] = f[i];
            held_n = 1;
        } /* else: a visible drop (cannot happen: a line takes ~60 us, a sample 1 ms) */
    } else if (tx_free() >= FRAME_LEN) {
        tx_put_unlocked(f, FRAME_LEN);
    } /* else: the transmit buffer is full: a visible drop */
}

static void ads_init(void) {
    cs_low();
    spi(ADS_RESET);
    cs_high();
    _delay_us(100); /* >= 50 us + 32 t_CLK after RESET */
    cs_low();
    spi(ADS_WREG(0, 4));
    for (uint8_t i = 0; i < 4; i++) spi(ads_config[i]);
    cs_high();
    cs_low();
    spi(ADS_RREG(0, 4));
    adc_ok = 1;
    for (uint8_t i = 0; i < 4; i++)
        if (spi(0x00) != ads_config[i]) adc_ok = 0;
    cs_high();
}

static void hw_init(void) {
    /* UART 8N1; U2X rounding as the Uno's USB bridge does it, so both ends agree. */
    UCSR0A = _BV(U2X0);
    uint16_t ubrr = (uint16_t)(((F_CPU / 8 + BAUD / 2) / BAUD) - 1);
    UBRR0H = (uint8_t)(ubrr >> 8);
    UBRR0L = (uint8_t)ubrr;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);

    /* SPI master, mode 1 (CPOL 0, CPHA 1), F_CPU / 4 = 4 MHz. D10 (SS) is CS, an output. */
    DDRB |= _BV(PB2) | _BV(PB3) | _BV(PB5);
    cs_high();
    SPCR = _BV(SPE) | _BV(MSTR) | _BV(CPHA);

    /* DRDY on D2 / INT0, falling edge, with the pull-up on. */
    DDRD &= (uint8_t)~_BV(DRDY_BIT);
    PORTD |= _BV(DRDY_BIT);
    EICRA = _BV(ISC01);

    /* Timer1: CTC on the CPU clock, TOP = F_CPU / RATE_HZ - 1 (16 MHz / 16000 = 1 kHz). */
    TCCR1A = 0;
    TCCR1B = _BV(WGM12) | _BV(CS10);
    OCR1A = (uint16_t)(F_CPU / RATE_HZ - 1);
}

/* A text line goes in whole, never inside a frame, with interrupts on: the sample clock
 * and the UART keep running; a frame finished meanwhile is held and follows the line. */
static void send_line(const char *s) {
    uint8_t n = 0;
    while (s[n]) n++;
    line_busy = 1;
    while (tx_free() < n) { /* the UART drains the buffer */
    }
    tx_put_unlocked((const uint8_t *)s, n);
    cli();
    line_busy = 0;
    if (held_n) {
        if (tx_free() >= FRAME_LEN) tx_put_unlocked(held, FRAME_LEN);
        held_n = 0;
    }
    sei();
}

static void start_stream(void) {
    cli();
    next_seq = 0;
    converting = 0;
    TCNT1 = 0;
    TIFR1 = _BV(OCF1A);
    EIFR = _BV(INTF0);
    EIMSK |= _BV(INT0);
    TIMSK1 |= _BV(OCIE1A);
    streaming = 1;
    sei();
}

static void stop_stream(void) {
    cli();
    streaming = 0;
    converting = 0;
    TIMSK1 &= (uint8_t)~_BV(OCIE1A);
    EIMSK &= (uint8_t)~_BV(INT0);
    sei();
}

/* The handshake reply; `adc` says whether the ADS1220 answered with the configuration. */
#define VERSION_LINE(adc)                                                                  \
    ("LCDAQ " PROTOCOL_VERSION " fw=" FW_VERSION " rate_hz=" STR(RATE_HZ) " bits=24 id=" DEVICE_ID \
     " build=" FW_BUILD " adc=" adc "\n")

static void handle(const char *line, uint8_t n) {
    if (n != 1) return;
    switch (line[0]) {
    case 'V':
        send_line(adc_ok ? VERSION_LINE("ADS1220") : VERSION_LINE("missing"));
        break;
    case 'S':
        start_stream();
        break;
    case 'X':
        stop_stream();
        break;
    default: /* unknown command: ignored */
        break;
    }
}

int main(void) {
    crc8_init();
    hw_init();
    sei();
    _delay_ms(1); /* ADS1220 power-up: 50 us + 32 t_CLK */
    ads_init();

    char line[LINE_MAX];
    uint8_t len = 0, overflow = 0;
    set_sleep_mode(SLEEP_MODE_IDLE);
    for (;;) {
        cli();
        if (rx_tail == rx_head) { /* nothing to do: sleep until the next interrupt */
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
            continue;
        }
        uint8_t c = rx_buf[rx_tail];
        rx_tail = (uint8_t)((rx_tail + 1) % RX_SIZE);
        sei();
        if (c == '\n') {
            uint8_t a = 0, b = len;
            while (a < b && (line[a] == ' ' || line[a] == '\t' || line[a] == '\r')) a++;
            while (b > a && (line[b - 1] == ' ' || line[b - 1] == '\t' || line[b - 1] == '\r')) b--;
            if (!overflow) handle(line + a, (uint8_t)(b - a));
            len = 0;
            overflow = 0;
        } else if (len < LINE_MAX - 1) {
            line[len++] = (char)c;
        } else {
            overflow = 1;
        }
    }
}
