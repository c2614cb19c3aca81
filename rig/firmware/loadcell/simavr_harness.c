/*
 * Test bench: runs the load-cell firmware image (loadcell.elf, the file that goes on the
 * board) in simavr on an ATmega328P at 16 MHz, with
 *   - its UART bridged to a pseudo-terminal that the host driver opens like the board's
 *     USB serial port (the slave's path is printed as "PTY <path>" on stdout);
 *   - an ADS1220 on its SPI bus (CS on PB2/D10, DRDY on PD2/D2): a behavioural model of
 *     the commands the firmware uses (RESET, WREG, RREG, START/SYNC, RDATA), the gain,
 *     reference and data-rate registers, the single-shot conversion time, and the 24-bit
 *     two's-complement result of the differential input sampled at START;
 *   - the differential input (volts) a piecewise-linear function of time read from a file
 *     of "t_s volts" lines, t = 0 at the first START/SYNC (the first sample of a stream).
 * Options:
 *   --elf FILE        the firmware image (required)
 *   --wave FILE       input waveform (default: 0 V)
 *   --vref V          external reference = bridge excitation (default 5.0)
 *   --log FILE        "S <cycle> <code>" per conversion (cycle of its START/SYNC) and
 *                     "R <cycle> <byte>" per byte from the host (when the UART took it)
 *   --speed X         emulated seconds per real second (default 1; 0 = as fast as it goes)
 *   --duration S      stop S emulated seconds after the first START (default: SIGTERM)
 *   --link PATH       also make PATH a symlink to the pty
 *   --live            the input is set from stdin instead: each line "<volts>" holds
 *                     from when the bench reads it (for a force that follows the rig)
 * At the end of --duration it prints "DONE cycles=<n> conversions=<n> restarted=<n>
 * awake_cycles=<n> ..." (awake: the CPU not asleep, since the first sample) and
 * keeps the pty open until SIGTERM.
 * Host -> AVR bytes go in when the UART's receive FIFO has room (simavr's XON/XOFF); AVR ->
 * host bytes are written to the pty as they leave the UART (a full pty pauses emulation).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_ioport.h>
#include <avr_spi.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_irq.h>

#define F_CPU 16000000u
#define POLL_CYCLES 1600u /* host I/O every 100 us of emulated time */

static avr_t *avr;
static volatile sig_atomic_t stop_requested;

/* --- waveform ------------------------------------------------------------------------ */
static double *wave_t, *wave_v;
static size_t wave_n;
static int live;         /* --live: the input comes from stdin */
static double live_v;    /* its latest value */
static char live_buf[256];
static size_t live_len;

static void live_poll(void) {
    ssize_t n = read(0, live_buf + live_len, sizeof live_buf - 1 - live_len);
    if (n <= 0) return;
    live_len += (size_t)n;
    live_buf[live_len] = 0;
    char *nl;
    while ((nl = memchr(live_buf, '\n', live_len)) != NULL) {
        *nl = 0;
        char *end;
        double v = strtod(live_buf, &end);
        if (end != live_buf) live_v = v;
        size_t used = (size_t)(nl - live_buf) + 1;
        memmove(live_buf, nl + 1, live_len - used);
        live_len -= used;
    }
    if (live_len == sizeof live_buf - 1) live_len = 0; /* an overlong line: dropped */
}

static void wave_load(const char *path) {
    FILE *f = fopen(path, "r");
    if (!f) {
        fprintf(stderr, "harness: cannot open --wave %s: %s\n", path, strerror(errno));
        exit(2);
    }
    size_t cap = 64;
    wave_t = malloc(cap * sizeof *wave_t);
    wave_v = malloc(cap * sizeof *wave_v);
    double t, v;
    while (fscanf(f, "%lf %lf", &t, &v) == 2) {
        if (wave_n == cap) {
            cap *= 2;
            wave_t = realloc(wave_t, cap * sizeof *wave_t);
            wave_v = realloc(wave_v, cap * sizeof *wave_v);
        }
        if (wave_n && t < wave_t[wave_n - 1]) {
            fprintf(stderr, "harness: --wave %s: times must not decrease\n", path);
            exit(2);
        }
        wave_t[wave_n] = t;
        wave_v[wave_n++] = v;
    }
    fclose(f);
}

static double wave_at(double t) {
    if (wave_n == 0) return 0.0;
    if (t <= wave_t[0]) return wave_v[0];
    if (t >= wave_t[wave_n - 1]) return wave_v[wave_n - 1];
    size_t lo = 0, hi = wave_n - 1; /* wave_t[lo] <= t < wave_t[hi] */
    while (hi - lo > 1) {
        size_t mid = (lo + hi) / 2;
        if (wave_t[mid] <= t) lo = mid; else hi = mid;
    }
    if (wave_t[hi] == wave_t[lo]) return wave_v[hi]; /* a step */
    double a = (t - wave_t[lo]) / (wave_t[hi] - wave_t[lo]);
    return wave_v[lo] + a * (wave_v[hi] - wave_v[lo]);
}

/* --- ADS1220 model ------------------------------------------------------------------- */
static struct {
    uint8_t reg[4];
    int cs_low;
    int wreg_left, wreg_idx;
    uint8_t out[8];
    int out_n, out_i;
    int converting;
    uint8_t data[3];
    double vref_ext;
    double conv_s_override;
    int64_t origin_cycle; /* cycle of the first START: t = 0 of the waveform */
    long conversions, restarted;
    FILE *log;
    avr_irq_t *drdy, *spi_in;
} ads = {.origin_cycle = -1};

static const double rate_normal[8] = {20, 45, 90, 175, 330, 600, 1000, 1000};
static const double rate_turbo[8] = {40, 90, 180, 350, 660, 1200, 2000, 2000};

static double ads_conv_s(void) {
    if (ads.conv_s_override > 0) return ads.conv_s_override;
    int dr = ads.reg[1] >> 5, mode = (ads.reg[1] >> 3) & 3;
    double rate = mode == 2 ? rate_turbo[dr] : mode == 1 ? rate_normal[dr] / 4 : rate_normal[dr];
    /* Single-shot: about 1.04 / rate (datasheet conversion-time table: 1000 SPS normal,
     * 1.04 ms; 2000 SPS turbo, about 0.52 ms). */
    return 1.04 / rate;
}

static avr_cycle_count_t ads_done(avr_t *a, avr_cycle_count_t when, void *param) {
    (void)a, (void)when, (void)param;
    if (!ads.converting) return 0;
    ads.converting = 0;
    memcpy(ads.out, ads.data, 3);
    ads.out_n = 3;
    ads.out_i = 0;
    avr_raise_irq(ads.drdy, 0);
    return 0;
}

static void ads_start(void) {
    int64_t now = (int64_t)avr->cycle;
    if (ads.origin_cycle < 0) ads.origin_cycle = now;
    if (ads.converting) {
        ads.restarted++;
        avr_cycle_timer_cancel(avr, ads_done, NULL);
    }
    int gain = (ads.reg[0] & 1) ? 1 : 1 << ((ads.reg[0] >> 1) & 7); /* PGA_BYPASS: gain 1 */
    double vref = ((ads.reg[2] >> 6) & 3) == 0 ? 2.048 : ads.vref_ext;
    double t = (double)(now - ads.origin_cycle) / F_CPU;
    double v = ((ads.reg[0] >> 4) == 0) ? (live ? live_v : wave_at(t)) : 0.0;
    double x = floor(v * gain / vref * 8388608.0 + 0.5);
    int32_t code = x > 8388607.0 ? 8388607 : x < -8388608.0 ? -8388608 : (int32_t)x;
    ads.data[0] = (uint8_t)(code >> 16);
    ads.data[1] = (uint8_t)(code >> 8);
    ads.data[2] = (uint8_t)code;
    ads.conversions++;
    if (ads.log) fprintf(ads.log, "S %lld %ld\n", (long long)now, (long)code);
    ads.converting = 1;
    ads.out_n = ads.out_i = 0;
    avr_raise_irq(ads.drdy, 1);
    avr_cycle_timer_register(avr, (avr_cycle_count_t)llround(ads_conv_s() * F_CPU), ads_done, NULL);
}

static void ads_byte(uint8_t din) {
    if (ads.wreg_left) {
        ads.reg[ads.wreg_idx++ & 3] = din;
        ads.wreg_left--;
        return;
    }
    if ((din & 0xFE) == 0x06) { /* RESET */
        memset(ads.reg, 0, sizeof ads.reg);
        ads.converting = 0;
        ads.out_n = ads.out_i = 0;
        avr_cycle_timer_cancel(avr, ads_done, NULL);
        avr_raise_irq(ads.drdy, 1);
    } else if ((din & 0xFE) == 0x08) { /* START/SYNC */
        ads_start();
    } else if ((din & 0xF0) == 0x10) { /* RDATA */
        memcpy(ads.out, ads.data, 3);
        ads.out_n = 3;
        ads.out_i = 0;
    } else if ((din & 0xF0) == 0x20) { /* RREG */
        int r = (din >> 2) & 3, n = (din & 3) + 1;
        for (int i = 0; i < n; i++) ads.out[i] = ads.reg[(r + i) & 3];
        ads.out_n = n;
        ads.out_i = 0;
    } else if ((din & 0xF0) == 0x40) { /* WREG */
        ads.wreg_idx = (din >> 2) & 3;
        ads.wreg_left = (din & 3) + 1;
    } /* anything else (0x00 while reading, POWERDOWN): no effect here */
}

/* A byte clocked by the master: DOUT is what the shift register held when it began. */
static void spi_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    if (!ads.cs_low) return; /* not selected: DOUT is high-impedance, DIN ignored */
    uint8_t dout = 0xFF;
    if (ads.out_i < ads.out_n) {
        dout = ads.out[ads.out_i++];
        avr_raise_irq(ads.drdy, 1); /* DRDY returns high when reading starts */
    }
    ads_byte((uint8_t)value);
    avr_raise_irq(ads.spi_in, dout);
}

static void cs_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    ads.cs_low = value == 0;
    if (!ads.cs_low) ads.wreg_left = 0;
}

/* --- UART <-> pty -------------------------------------------------------------------- */
static int pty_master = -1, pty_slave = -1;
static uint8_t out_buf[4096];
static size_t out_len;
static uint8_t in_buf[4096];
static size_t in_len, in_pos;
static int uart_xon = 1;
static avr_irq_t *uart_in;

static void pty_flush(void) {
    size_t done = 0;
    while (done < out_len) {
        ssize_t n = write(pty_master, out_buf + done, out_len - done);
        if (n > 0) {
            done += (size_t)n;
        } else if (n < 0 && (errno == EAGAIN || errno == EINTR)) {
            struct pollfd p = {.fd = pty_master, .events = POLLOUT};
            poll(&p, 1, 100);
            if (stop_requested) break;
        } else {
            break; /* the host end is gone: drop */
        }
    }
    out_len = 0;
}

static void uart_out_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)param;
    if (out_len == sizeof out_buf) pty_flush();
    out_buf[out_len++] = (uint8_t)value;
}

static void xon_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)value, (void)param;
    uart_xon = 1;
}

static void xoff_hook(avr_irq_t *irq, uint32_t value, void *param) {
    (void)irq, (void)value, (void)param;
    uart_xon = 0;
}

static void host_io(void) {
    if (out_len) pty_flush();
    if (live) live_poll();
    if (in_pos == in_len) {
        in_pos = in_len = 0;
        ssize_t n = read(pty_master, in_buf, sizeof in_buf);
        if (n > 0) in_len = (size_t)n;
    }
    int got = 0;
    while (uart_xon && in_pos < in_len) {
        if (ads.log) fprintf(ads.log, "R %llu %u\n", (unsigned long long)avr->cycle, in_buf[in_pos]);
        avr_raise_irq(uart_in, in_buf[in_pos++]);
        got = 1;
    }
    if (got && ads.log) fflush(ads.log); /* the log is complete up to the last host byte */
}

static void open_pty(const char *link) {
    pty_master = posix_openpt(O_RDWR | O_NOCTTY);
    if (pty_master < 0 || grantpt(pty_master) || unlockpt(pty_master)) {
        perror("harness: pty");
        exit(1);
    }
    const char *name = ptsname(pty_master);
    pty_slave = open(name, O_RDWR | O_NOCTTY); /* held open: no hang-up between host opens */
    struct termios tio;
    tcgetattr(pty_slave, &tio);
    cfmakeraw(&tio);
    tcsetattr(pty_slave, TCSANOW, &tio);
    tcgetattr(pty_master, &tio);
    cfmakeraw(&tio);
    tcsetattr(pty_master, TCSANOW, &tio);
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
    if (link) {
        unlink(link);
        if (symlink(name, link)) {
            perror("harness: --link");
            exit(1);
        }
    }
    printf("PTY %s\n", name);
    fflush(stdout);
}

static void on_signal(int sig) {
    (void)sig;
    stop_requested = 1;
}

/* simavr's default sleep callback waits in real time while the AVR sleeps; the --speed
 * throttle below does that job (or none), so sleeping costs no real time here. */
static void no_sleep(avr_t *a, avr_cycle_count_t how_long) { (void)a, (void)how_long; }

static double mono_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv) {
    const char *elf = NULL, *wave = NULL, *log = NULL, *link = NULL;
    double speed = 1.0, duration = -1.0;
    ads.vref_ext = 5.0;
    static const struct option opts[] = {
        {"elf", 1, 0, 'e'}, {"wave", 1, 0, 'w'},     {"vref", 1, 0, 'r'}, {"log", 1, 0, 'l'},
        {"speed", 1, 0, 's'}, {"duration", 1, 0, 'd'}, {"link", 1, 0, 'k'}, {"conv-s", 1, 0, 'c'},
        {"live", 0, 0, 'v'}, {0, 0, 0, 0}};
    int c;
    while ((c = getopt_long(argc, argv, "", opts, NULL)) != -1) {
        switch (c) {
        case 'e': elf = optarg; break;
        case 'w': wave = optarg; break;
        case 'r': ads.vref_ext = atof(optarg); break;
        case 'l': log = optarg; break;
        case 's': speed = atof(optarg); break;
        case 'd': duration = atof(optarg); break;
        case 'k': link = optarg; break;
        case 'c': ads.conv_s_override = atof(optarg); break;
        case 'v': live = 1; break;
        default: fprintf(stderr, "harness: unknown option\n"); return 2;
        }
    }
    if (!elf) {
        fprintf(stderr, "harness: --elf FILE is required\n");
        return 2;
    }
    if (wave) wave_load(wave);
    if (live) fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
    if (log && !(ads.log = fopen(log, "w"))) {
        fprintf(stderr, "harness: cannot write --log %s: %s\n", log, strerror(errno));
        return 2;
    }

    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw)) {
        fprintf(stderr, "harness: cannot read %s\n", elf);
        return 2;
    }
    strcpy(fw.mmcu, "atmega328p");
    fw.frequency = F_CPU;
    avr = avr_make_mcu_by_name(fw.mmcu);
    if (!avr) {
        fprintf(stderr, "harness: simavr has no atmega328p\n");
        return 1;
    }
    avr_init(avr);
    avr_load_firmware(avr, &fw);
    avr->log = 0;
    avr->sleep = no_sleep;

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            uart_out_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            xon_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            xoff_hook, NULL);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_SPI_GETIRQ(0), SPI_IRQ_OUTPUT),
                            spi_hook, NULL);
    ads.spi_in = avr_io_getirq(avr, AVR_IOCTL_SPI_GETIRQ(0), SPI_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 2), cs_hook, NULL);
    ads.drdy = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 2);
    ads.cs_low = 0;

    open_pty(link);
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGPIPE, SIG_IGN);

    avr_raise_irq(ads.drdy, 1);
    double t0 = mono_s();
    avr_cycle_count_t next_io = 0;
    int64_t span = duration >= 0 ? (int64_t)llround(duration * F_CPU) : -1;
    int state = cpu_Running;
    avr_cycle_count_t awake = 0; /* cycles the CPU ran (not asleep) since the first sample */
    while (!stop_requested && state != cpu_Done && state != cpu_Crashed) {
        avr_cycle_count_t before = avr->cycle;
        int was = avr->state;
        state = avr_run(avr);
        if (was == cpu_Running && avr->state == cpu_Running && ads.origin_cycle >= 0)
            awake += avr->cycle - before; /* counted from the first sample on */
        if (avr->cycle < next_io) continue;
        next_io = avr->cycle + POLL_CYCLES;
        host_io();
        if (span >= 0 && ads.origin_cycle >= 0 && (int64_t)avr->cycle >= ads.origin_cycle + span)
            break;
        if (speed > 0) { /* keep emulated time at `speed` x real time */
            double ahead = (double)avr->cycle / F_CPU / speed - (mono_s() - t0);
            if (ahead > 0.0005) {
                struct timespec ts = {0, (long)(ahead * 1e9)};
                nanosleep(&ts, NULL);
            }
        }
    }
    pty_flush();
    if (ads.log) fclose(ads.log);
    printf("DONE cycles=%llu conversions=%ld restarted=%ld awake_cycles=%llu state=%d\n",
           (unsigned long long)avr->cycle, ads.conversions, ads.restarted,
           (unsigned long long)awake, state);
    fflush(stdout);
    /* The pty stays open (the board halted, the cable still in) until SIGTERM, so the host
     * reads every byte that was sent. */
    while (!stop_requested) pause();
    return state == cpu_Crashed ? 1 : 0;
}
