/*
 * nano_sim: the real fingertip sketch (its .elf) on a simulated ATmega328P (simavr),
 * with UART0 bridged to a pseudo-terminal and the three analog inputs on a control socket.
 *
 * Why a harness of our own instead of `simavr -f ...`: the stock runner prints the UART on
 * its console and cannot take bytes from a host, set ADC voltages, or hold simulated time
 * to the wall clock.  This one makes the emulated Nano look like the real board's USB
 * serial port, so the driver (SensorLink) opens the pty path exactly as /dev/ttyUSB0.
 *
 * On start it prints exactly one JSON line on stdout, like hardware_sim:
 *     {"sensor_port": "...", "control": "...", "pty": "/dev/pts/N", ...}
 * Everything simavr itself logs goes to stderr.  SIGINT/SIGTERM end it cleanly (exit 0).
 *
 * Control socket (Unix stream socket, one text command per line, one JSON reply per line):
 *     adc CH MV            set analog input CH (0..7) to MV millivolts
 *     adcs MV0 MV1 MV2     set A0..A2 at the same simulated instant
 *     status               simulated time, cycles, byte counters, speed, state
 *     pause | run          stop / resume simulated time
 *     speed X | fast       pace at X simulated seconds per wall second / as fast as possible
 *     stop_at US           pause when the simulated time reaches US microseconds (0: never)
 *     reset                reset the MCU (the sketch boots again and sends its banner)
 *     quit                 exit as on SIGTERM
 *
 * Timing: the emulated UART is paced by simavr (its word time counts 11 bits: it always adds
 * a parity bit, so 1 Mbaud carries 1 byte per 11 us instead of 10).  Host bytes are fed into
 * the UART one word time apart, honouring simavr's XON/XOFF, so none are lost to its 64-byte
 * input FIFO.  Board bytes are written to the pty as the sketch sends them (within 1 ms of
 * simulated time).  In --fast mode the simulation waits for a slow reader instead of dropping
 * bytes; at a fixed speed, bytes nobody reads are dropped after PACED_TX_BACKLOG (counted).
 *
 * --record FILE writes one little-endian u64 per event: (cycle << 10) | (kind << 8) | byte, with
 * kind 0 = a byte board to host (cycle = when the sketch wrote UDR0), 1 = a byte host to board
 * (cycle = when it entered the UART), 2 = the clock vector was raised (byte 0).  The cycle
 * counter runs at --freq Hz from reset.  The clock vector (--clock-vector, default 11 =
 * TIMER1_COMPA on the ATmega328P, the sketch's sample clock) is also counted in `status`
 * (clock_ticks, clock_first_us, clock_last_us): the slot instants, which the frames'
 * timestamps count from the first tick minus one period.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <simavr/avr_adc.h>
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_interrupts.h>
#include <simavr/sim_irq.h>
#include <simavr/sim_cycle_timers.h>
#include <simavr/sim_time.h>

#define SLICE_US 1000u               /* simulated time run between two looks at the fds */
#define MAX_LAG_US 50000u            /* behind the wall clock by more: give up catching up */
#define TX_RING (1u << 20)           /* board->host bytes waiting for the pty */
#define FAST_TX_BACKLOG (64u * 1024) /* fast mode: stop simulating beyond this until read */
#define PACED_TX_BACKLOG 4096u       /* fixed speed: drop beyond this (a USB-serial chip's */
                                     /* buffer is smaller; the pty itself holds ~64 KiB) */
#define RX_RING (64u * 1024)         /* host->board bytes waiting for the UART */
#define MAX_CLIENTS 8
#define LINE_MAX_LEN 256
#define N_ADC 8

typedef struct {
  uint8_t *buf;
  uint32_t size, head, tail; /* head: next write, tail: next read; size is a power of two */
} ring_t;

static uint32_t ring_used(const ring_t *r) { return r->head - r->tail; }
static uint32_t ring_free(const ring_t *r) { return r->size - ring_used(r); }
static void ring_put(ring_t *r, uint8_t b) { r->buf[r->head++ & (r->size - 1)] = b; }
static uint8_t ring_get(ring_t *r) { return r->buf[r->tail++ & (r->size - 1)]; }

typedef struct {
  int fd;
  char line[LINE_MAX_LEN];
  size_t len;
} client_t;

typedef struct {
  avr_t *avr;
  avr_uart_t *uart;
  avr_irq_t *uart_in;
  avr_irq_t *adc_irq[N_ADC];
  uint32_t adc_mv[N_ADC];

  int master, slave;
  char pty_name[128];
  char link_path[512];
  char control_path[512];
  char tmpdir[256];
  int listen_fd;
  client_t clients[MAX_CLIENTS];

  ring_t tx, rx;
  int xoff;
  int rx_pump_running;
  FILE *record;

  int paused, fast;
  double speed;
  avr_cycle_count_t stop_at_cycle; /* 0: none */
  /* pacing: at wall time base_wall the simulation was at base_cycle */
  double base_wall;
  avr_cycle_count_t base_cycle;
  double run_wall; /* wall seconds spent running (not paused), for the speed figure */
  avr_cycle_count_t run_cycles;

  uint64_t tx_bytes, tx_dropped, rx_bytes, lag_resets, resets;
  uint32_t vcc_mv;
  int clock_vector;
  avr_int_vector_t *clock_vec;
  uint64_t clock_ticks;
  avr_cycle_count_t clock_first, clock_last;
  int exit_on_stdin_eof;
} sim_t;

static volatile sig_atomic_t g_stop = 0;
static int g_log_level = LOG_ERROR;

static void on_signal(int sig) {
  (void)sig;
  g_stop = 1;
}

static double wall_now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static void die(const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  fprintf(stderr, "nano_sim: ");
  vfprintf(stderr, fmt, ap);
  fprintf(stderr, "\n");
  va_end(ap);
  exit(2);
}

/* simavr logs to stdout by default; stdout carries only our JSON line. */
static void logger(avr_t *avr, const int level, const char *fmt, va_list ap) {
  (void)avr;
  if (level <= g_log_level) vfprintf(stderr, fmt, ap);
}

/* ---- UART ------------------------------------------------------------------------------ */
enum { REC_TX = 0, REC_RX = 1, REC_CLOCK = 2 };

static void record_event(sim_t *s, int kind, uint8_t b) {
  if (!s->record) return;
  uint64_t v = ((uint64_t)s->avr->cycle << 10) | ((uint64_t)kind << 8) | b;
  uint8_t le[8];
  for (int i = 0; i < 8; i++) le[i] = (uint8_t)(v >> (8 * i));
  fwrite(le, 1, sizeof le, s->record);
}

static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  sim_t *s = param;
  uint8_t b = (uint8_t)value;
  s->tx_bytes++;
  record_event(s, REC_TX, b);
  if (ring_free(&s->tx) == 0 || (!s->fast && ring_used(&s->tx) >= PACED_TX_BACKLOG)) {
    s->tx_dropped++; /* nobody reads the port: a real USB-serial chip drops these too */
    return;
  }
  ring_put(&s->tx, b);
}

static void uart_xon_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  ((sim_t *)param)->xoff = 0;
}

static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  ((sim_t *)param)->xoff = value != 0;
}

static avr_cycle_count_t uart_word_cycles(sim_t *s) {
  if (s->uart && s->uart->cycles_per_byte) return s->uart->cycles_per_byte;
  return avr_usec_to_cycles(s->avr, 11); /* 1 Mbaud as simavr counts it */
}

/* One host byte into the UART per word time, so its FIFO never overflows. */
static avr_cycle_count_t rx_pump(struct avr_t *avr, avr_cycle_count_t when, void *param) {
  (void)avr;
  sim_t *s = param;
  if (ring_used(&s->rx) == 0) {
    s->rx_pump_running = 0;
    return 0;
  }
  if (!s->xoff) {
    uint8_t b = ring_get(&s->rx);
    record_event(s, REC_RX, b);
    avr_raise_irq(s->uart_in, b);
  }
  return when + uart_word_cycles(s);
}

static void start_rx_pump(sim_t *s) {
  if (s->rx_pump_running || ring_used(&s->rx) == 0) return;
  s->rx_pump_running = 1;
  avr_cycle_timer_register(s->avr, uart_word_cycles(s), rx_pump, s);
}

/* The clock vector's "pending" IRQ fires when its flag is raised: the slot instant.  simavr
 * raises it even while the interrupt is disabled (the Arduino core's PWM setup of Timer1
 * matches long before the sketch takes the timer over), so only enabled ones count. */
static void clock_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  sim_t *s = param;
  if (!value || !avr_regbit_get(s->avr, s->clock_vec->enable)) return;
  if (!s->clock_ticks) s->clock_first = s->avr->cycle;
  s->clock_last = s->avr->cycle;
  s->clock_ticks++;
  record_event(s, REC_CLOCK, 0);
}

/* ---- the MCU --------------------------------------------------------------------------- */
static void apply_adc(sim_t *s) {
  for (int ch = 0; ch < N_ADC; ch++) avr_raise_irq(s->adc_irq[ch], s->adc_mv[ch]);
}

static void setup_avr(sim_t *s, const char *elf, const char *mcu, uint32_t freq, uint32_t vcc_mv) {
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(elf, &fw) != 0) die("cannot read firmware %s", elf);
  s->avr = avr_make_mcu_by_name(mcu);
  if (!s->avr) die("simavr does not know the MCU %s", mcu);
  avr_init(s->avr);
  s->avr->log = (uint8_t)(g_log_level > 15 ? 15 : g_log_level);
  fw.frequency = freq;
  fw.vcc = fw.avcc = fw.aref = vcc_mv;
  avr_load_firmware(s->avr, &fw);
  /* the ADC's default reference is 3300 mV; the Nano's AVcc and the dividers run at 5 V */
  s->avr->frequency = freq;
  s->avr->vcc = s->avr->avcc = s->avr->aref = vcc_mv;
  s->vcc_mv = vcc_mv;

  uint32_t flags = 0;
  avr_ioctl(s->avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP); /* no console, no usleep */
  avr_ioctl(s->avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  for (avr_io_t *io = s->avr->io_port; io; io = io->next) {
    if (io->irq_ioctl_get == AVR_IOCTL_UART_GETIRQ('0')) s->uart = (avr_uart_t *)io;
  }
  s->uart_in = avr_io_getirq(s->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(s->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                          uart_out_hook, s);
  avr_irq_register_notify(avr_io_getirq(s->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                          uart_xon_hook, s);
  avr_irq_register_notify(avr_io_getirq(s->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                          uart_xoff_hook, s);
  for (int ch = 0; ch < N_ADC; ch++) {
    s->adc_irq[ch] = avr_io_getirq(s->avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + ch);
  }
  if (s->clock_vector > 0) {
    for (int i = 0; i < s->avr->interrupts.vector_count; i++) {
      avr_int_vector_t *vec = s->avr->interrupts.vector[i];
      if (vec && vec->vector == s->clock_vector) s->clock_vec = vec;
    }
    if (!s->clock_vec) die("no interrupt vector %d on %s", s->clock_vector, mcu);
    avr_irq_register_notify(s->clock_vec->irq + AVR_INT_IRQ_PENDING, clock_hook, s);
  }
  apply_adc(s);
}

static void reset_avr(sim_t *s) {
  avr_cycle_timer_cancel(s->avr, rx_pump, s);
  s->rx_pump_running = 0;
  s->xoff = 0;
  avr_reset(s->avr);
  s->avr->vcc = s->avr->avcc = s->avr->aref = s->vcc_mv;
  apply_adc(s);
  s->resets++;
  s->clock_ticks = 0;
  start_rx_pump(s);
}

static double sim_us(const sim_t *s) {
  return (double)s->avr->cycle * 1e6 / (double)s->avr->frequency;
}

static void rebase(sim_t *s, double now) {
  s->base_wall = now;
  s->base_cycle = s->avr->cycle;
}

/* ---- pty --------------------------------------------------------------------------------- */
static void open_pty(sim_t *s) {
  s->master = posix_openpt(O_RDWR | O_NOCTTY);
  if (s->master < 0 || grantpt(s->master) != 0 || unlockpt(s->master) != 0) {
    die("cannot create a pseudo-terminal: %s", strerror(errno));
  }
  const char *name = ptsname(s->master);
  if (!name) die("ptsname: %s", strerror(errno));
  snprintf(s->pty_name, sizeof s->pty_name, "%s", name);
  /* keep a slave fd open: without one the master reads EIO whenever the host closes it */
  s->slave = open(s->pty_name, O_RDWR | O_NOCTTY);
  if (s->slave < 0) die("open %s: %s", s->pty_name, strerror(errno));
  struct termios tio;
  if (tcgetattr(s->slave, &tio) == 0) {
    cfmakeraw(&tio); /* no echo, no line discipline, before the sketch writes anything */
    tcsetattr(s->slave, TCSANOW, &tio);
  }
  fcntl(s->master, F_SETFL, fcntl(s->master, F_GETFL) | O_NONBLOCK);
  if (s->link_path[0]) {
    char tmp[600];
    snprintf(tmp, sizeof tmp, "%s.tmp", s->link_path);
    unlink(tmp);
    if (symlink(s->pty_name, tmp) != 0 || rename(tmp, s->link_path) != 0) {
      die("cannot link %s -> %s: %s", s->link_path, s->pty_name, strerror(errno));
    }
  }
}

static void flush_tx(sim_t *s) {
  uint8_t chunk[4096];
  while (ring_used(&s->tx)) {
    uint32_t n = 0;
    uint32_t tail = s->tx.tail;
    while (n < sizeof chunk && tail != s->tx.head) chunk[n++] = s->tx.buf[tail++ & (s->tx.size - 1)];
    ssize_t w = write(s->master, chunk, n);
    if (w <= 0) return; /* the pty is full (EAGAIN): try again when it is writable */
    s->tx.tail += (uint32_t)w;
  }
}

static void read_host(sim_t *s) {
  uint8_t buf[4096];
  while (ring_free(&s->rx) > 0) {
    size_t want = ring_free(&s->rx) < sizeof buf ? ring_free(&s->rx) : sizeof buf;
    ssize_t n = read(s->master, buf, want);
    if (n <= 0) break; /* EAGAIN, or EIO while no process has the slave open */
    for (ssize_t i = 0; i < n; i++) ring_put(&s->rx, buf[i]);
    s->rx_bytes += (uint64_t)n;
  }
  start_rx_pump(s);
}

/* ---- control socket ------------------------------------------------------------------------ */
static void open_control(sim_t *s) {
  struct sockaddr_un addr;
  memset(&addr, 0, sizeof addr);
  addr.sun_family = AF_UNIX;
  if (strlen(s->control_path) >= sizeof addr.sun_path) die("control path too long");
  strcpy(addr.sun_path, s->control_path);
  unlink(s->control_path);
  s->listen_fd = socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (s->listen_fd < 0 || bind(s->listen_fd, (struct sockaddr *)&addr, sizeof addr) != 0 ||
      listen(s->listen_fd, 4) != 0) {
    die("control socket %s: %s", s->control_path, strerror(errno));
  }
  for (int i = 0; i < MAX_CLIENTS; i++) s->clients[i].fd = -1;
}

/* Returns 0, so that a command handler can end with `return reply(...)`. */
static int reply(client_t *c, const char *fmt, ...) {
  char buf[1024];
  va_list ap;
  va_start(ap, fmt);
  int n = vsnprintf(buf, sizeof buf - 1, fmt, ap);
  va_end(ap);
  if (n < 0) return 0;
  if (n > (int)sizeof buf - 2) n = (int)sizeof buf - 2;
  buf[n++] = '\n';
  /* replies are short; a client that does not read them loses them */
  if (send(c->fd, buf, (size_t)n, MSG_NOSIGNAL | MSG_DONTWAIT) < 0) {
    fprintf(stderr, "nano_sim: control reply lost: %s\n", strerror(errno));
  }
  return 0;
}

static const char *state_name(const sim_t *s) {
  if (s->avr->state == cpu_Crashed) return "crashed";
  if (s->avr->state == cpu_Done) return "done";
  return s->paused ? "paused" : "running";
}

static int reply_status(sim_t *s, client_t *c) {
  double run_wall = s->run_wall;
  avr_cycle_count_t run_cycles = s->run_cycles;
  double emu_speed = run_wall > 0 ? (double)run_cycles / (double)s->avr->frequency / run_wall : 0;
  double per_us = 1e6 / (double)s->avr->frequency;
  if (s->record) fflush(s->record); /* so a client may read the record up to now */
  return reply(c,
        "{\"ok\": true, \"sim_us\": %.3f, \"cycle\": %llu, \"freq\": %u, \"state\": \"%s\", "
        "\"fast\": %s, \"speed\": %g, \"emulation_speed\": %.4f, \"run_wall_s\": %.6f, "
        "\"stop_at_us\": %.3f, \"tx_bytes\": %llu, \"tx_dropped\": %llu, \"tx_backlog\": %u, "
        "\"rx_bytes\": %llu, \"rx_backlog\": %u, \"lag_resets\": %llu, \"resets\": %llu, "
        "\"uart_word_cycles\": %llu, \"clock_ticks\": %llu, \"clock_first_us\": %.3f, "
        "\"clock_last_us\": %.3f, \"adc_mv\": [%u, %u, %u]}",
        sim_us(s), (unsigned long long)s->avr->cycle, s->avr->frequency, state_name(s),
        s->fast ? "true" : "false", s->speed, emu_speed, run_wall,
        (double)s->stop_at_cycle * 1e6 / (double)s->avr->frequency,
        (unsigned long long)s->tx_bytes, (unsigned long long)s->tx_dropped, ring_used(&s->tx),
        (unsigned long long)s->rx_bytes, ring_used(&s->rx), (unsigned long long)s->lag_resets,
        (unsigned long long)s->resets, (unsigned long long)uart_word_cycles(s),
        (unsigned long long)s->clock_ticks, (double)s->clock_first * per_us,
        (double)s->clock_last * per_us, s->adc_mv[0],
        s->adc_mv[1], s->adc_mv[2]);
}

static int parse_mv(const char *tok, uint32_t *out) {
  char *end;
  errno = 0;
  long v = strtol(tok, &end, 10);
  if (errno || end == tok || *end || v < 0 || v > 100000) return -1;
  *out = (uint32_t)v;
  return 0;
}

static int execute(sim_t *s, client_t *c, char *line) {
  char *argv[8];
  int argc = 0;
  for (char *tok = strtok(line, " \t\r"); tok && argc < 8; tok = strtok(NULL, " \t\r")) {
    argv[argc++] = tok;
  }
  if (argc == 0) return reply(c, "{\"ok\": false, \"error\": \"empty command\"}");
  const char *cmd = argv[0];
  double now = wall_now();
  if (!strcmp(cmd, "adc") && argc == 3) {
    uint32_t mv;
    int ch = atoi(argv[1]);
    if (ch < 0 || ch >= N_ADC || parse_mv(argv[2], &mv)) {
      return reply(c, "{\"ok\": false, \"error\": \"usage: adc CH(0..7) MV(0..100000)\"}");
    }
    s->adc_mv[ch] = mv;
    avr_raise_irq(s->adc_irq[ch], mv);
    return reply(c, "{\"ok\": true, \"sim_us\": %.3f}", sim_us(s));
  }
  if (!strcmp(cmd, "adcs") && argc == 4) {
    uint32_t mv[3];
    for (int i = 0; i < 3; i++) {
      if (parse_mv(argv[1 + i], &mv[i])) {
        return reply(c, "{\"ok\": false, \"error\": \"usage: adcs MV0 MV1 MV2\"}");
      }
    }
    for (int i = 0; i < 3; i++) {
      s->adc_mv[i] = mv[i];
      avr_raise_irq(s->adc_irq[i], mv[i]);
    }
    return reply(c, "{\"ok\": true, \"sim_us\": %.3f}", sim_us(s));
  }
  if (!strcmp(cmd, "status")) return reply_status(s, c);
  if (!strcmp(cmd, "pause")) {
    s->paused = 1;
    return reply(c, "{\"ok\": true, \"sim_us\": %.3f}", sim_us(s));
  }
  if (!strcmp(cmd, "run")) {
    if (s->stop_at_cycle && s->avr->cycle >= s->stop_at_cycle) s->stop_at_cycle = 0;
    s->paused = 0;
    rebase(s, now);
    return reply(c, "{\"ok\": true, \"sim_us\": %.3f}", sim_us(s));
  }
  if (!strcmp(cmd, "fast")) {
    s->fast = 1;
    return reply(c, "{\"ok\": true}");
  }
  if (!strcmp(cmd, "speed") && argc == 2) {
    double x = atof(argv[1]);
    if (!(x > 0 && x <= 1000)) return reply(c, "{\"ok\": false, \"error\": \"speed 0 < X <= 1000\"}");
    s->speed = x;
    s->fast = 0;
    rebase(s, now);
    return reply(c, "{\"ok\": true}");
  }
  if (!strcmp(cmd, "stop_at") && argc == 2) {
    double us = atof(argv[1]);
    s->stop_at_cycle = us > 0 ? (avr_cycle_count_t)(us * 1e-6 * s->avr->frequency) : 0;
    return reply(c, "{\"ok\": true}");
  }
  if (!strcmp(cmd, "reset")) {
    reset_avr(s);
    return reply(c, "{\"ok\": true, \"sim_us\": %.3f}", sim_us(s));
  }
  if (!strcmp(cmd, "quit")) {
    g_stop = 1;
    return reply(c, "{\"ok\": true}");
  }
  return reply(c,
               "{\"ok\": false, \"error\": \"unknown command or arguments; known: adc, adcs, "
               "status, pause, run, speed, fast, stop_at, reset, quit\"}");
}

static void read_client(sim_t *s, client_t *c) {
  char buf[1024];
  ssize_t n = recv(c->fd, buf, sizeof buf, MSG_DONTWAIT);
  if (n == 0 || (n < 0 && errno != EAGAIN && errno != EINTR)) {
    close(c->fd);
    c->fd = -1;
    c->len = 0;
    return;
  }
  for (ssize_t i = 0; i < n; i++) {
    if (buf[i] == '\n') {
      c->line[c->len] = 0;
      execute(s, c, c->line);
      c->len = 0;
    } else if (c->len < LINE_MAX_LEN - 1) {
      c->line[c->len++] = buf[i];
    }
  }
}

static void accept_client(sim_t *s) {
  int fd = accept4(s->listen_fd, NULL, NULL, SOCK_NONBLOCK | SOCK_CLOEXEC);
  if (fd < 0) return;
  for (int i = 0; i < MAX_CLIENTS; i++) {
    if (s->clients[i].fd < 0) {
      s->clients[i].fd = fd;
      s->clients[i].len = 0;
      return;
    }
  }
  close(fd);
}

/* ---- the loop ------------------------------------------------------------------------------ */
/* How many cycles the simulation may run now; 0 when it must wait (and *wait_s for how long). */
static avr_cycle_count_t budget(sim_t *s, double now, double *wait_s) {
  *wait_s = 0.1;
  if (s->paused || s->avr->state == cpu_Done || s->avr->state == cpu_Crashed) return 0;
  avr_cycle_count_t slice = avr_usec_to_cycles(s->avr, SLICE_US);
  avr_cycle_count_t limit = s->avr->cycle + slice;
  if (s->fast) {
    if (ring_used(&s->tx) >= FAST_TX_BACKLOG) return 0; /* wait for the reader (POLLOUT) */
  } else {
    double allowed = (double)s->base_cycle +
                     (now - s->base_wall) * s->speed * (double)s->avr->frequency;
    double lag = allowed - (double)s->avr->cycle;
    if (lag > (double)avr_usec_to_cycles(s->avr, MAX_LAG_US)) {
      s->lag_resets++; /* the machine is too slow (or was stopped): do not burst to catch up */
      rebase(s, now);
      allowed = (double)s->avr->cycle + (double)slice;
    }
    if (allowed < (double)s->avr->cycle + (double)slice) {
      *wait_s = ((double)s->avr->cycle + (double)slice - allowed) /
                ((double)s->avr->frequency * s->speed);
      return 0;
    }
  }
  if (s->stop_at_cycle) {
    if (s->avr->cycle >= s->stop_at_cycle) {
      s->paused = 1;
      return 0;
    }
    if (limit > s->stop_at_cycle) limit = s->stop_at_cycle;
  }
  return limit;
}

static void run_loop(sim_t *s) {
  struct pollfd pfd[3 + MAX_CLIENTS];
  rebase(s, wall_now());
  while (!g_stop) {
    double now = wall_now();
    double wait_s;
    avr_cycle_count_t limit = budget(s, now, &wait_s);
    if (limit) {
      avr_cycle_count_t start = s->avr->cycle;
      while (s->avr->cycle < limit) {
        int st = avr_run(s->avr);
        if (st == cpu_Done || st == cpu_Crashed) {
          fprintf(stderr, "nano_sim: the MCU %s at %.3f us (pc 0x%04x)\n",
                  st == cpu_Done ? "stopped" : "crashed", sim_us(s), (unsigned)s->avr->pc);
          break;
        }
      }
      double after = wall_now();
      s->run_cycles += s->avr->cycle - start;
      s->run_wall += after - now;
      wait_s = 0;
    }
    flush_tx(s);
    int n = 0;
    pfd[n++] = (struct pollfd){.fd = s->master,
                               .events = (short)((ring_free(&s->rx) ? POLLIN : 0) |
                                                 (ring_used(&s->tx) ? POLLOUT : 0))};
    pfd[n++] = (struct pollfd){.fd = s->listen_fd, .events = POLLIN};
    int stdin_slot = -1;
    if (s->exit_on_stdin_eof) {
      stdin_slot = n;
      pfd[n++] = (struct pollfd){.fd = 0, .events = POLLIN};
    }
    int first_client = n;
    for (int i = 0; i < MAX_CLIENTS; i++) {
      pfd[n++] = (struct pollfd){.fd = s->clients[i].fd, .events = POLLIN};
    }
    int timeout_ms = (int)(wait_s * 1000.0);
    if (wait_s > 0 && timeout_ms == 0) timeout_ms = 1;
    if (limit && s->fast) timeout_ms = 0;
    int r = poll(pfd, (nfds_t)n, timeout_ms);
    if (r < 0) continue; /* EINTR: a signal; the loop condition sees it */
    if (r == 0) continue;
    if (pfd[0].revents & POLLIN) read_host(s);
    if (pfd[0].revents & POLLOUT) flush_tx(s);
    if (pfd[1].revents & POLLIN) accept_client(s);
    if (stdin_slot >= 0 && pfd[stdin_slot].revents) {
      char b[256];
      ssize_t k = read(0, b, sizeof b);
      if (k <= 0) g_stop = 1; /* the parent is gone: do not linger as an orphan */
    }
    for (int i = 0; i < MAX_CLIENTS; i++) {
      if (s->clients[i].fd >= 0 && pfd[first_client + i].revents) read_client(s, &s->clients[i]);
    }
  }
}

/* ---- main ------------------------------------------------------------------------------------ */
static void usage(void) {
  fprintf(stderr,
          "usage: nano_sim [options] FIRMWARE.elf\n"
          "  --dir DIR         put the pty link (DIR/sensor) and DIR/control.sock here\n"
          "  --link PATH       stable symlink to the pty (default DIR/sensor, or none)\n"
          "  --control PATH    control socket (default DIR/control.sock)\n"
          "  --speed X         simulated seconds per wall second (default 1)\n"
          "  --fast            as fast as possible; waits for a slow reader, never drops\n"
          "  --paused          start paused (control: run)\n"
          "  --stop-at-us N    pause when the simulated time reaches N us\n"
          "  --mv A,B,C        initial A0..A2 inputs in millivolts (default 0,0,0)\n"
          "  --record FILE     log every UART byte and clock tick with its cycle (see the source)\n"
          "  --clock-vector N  interrupt counted as the sample clock (default 11, TIMER1_COMPA;\n"
          "                    0: none)\n"
          "  --mcu NAME        default atmega328p;  --freq HZ  default 16000000\n"
          "  --vcc MV          AVcc/AREF/Vcc in millivolts (default 5000)\n"
          "  --exit-on-stdin-eof  exit when stdin closes (the parent died)\n"
          "  -v                simavr's own log on stderr (repeat for more)\n");
  exit(2);
}

int main(int argc, char **argv) {
  static sim_t sim;
  sim_t *s = &sim;
  const char *elf = NULL, *dir = NULL, *mcu = "atmega328p", *record = NULL;
  uint32_t freq = 16000000, vcc = 5000;
  double stop_at_us = 0;
  s->speed = 1.0;
  s->clock_vector = 11; /* TIMER1_COMPA_vect on the ATmega328P: the sketch's sample clock */
  s->master = s->slave = s->listen_fd = -1;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i];
    const char *v = i + 1 < argc ? argv[i + 1] : NULL;
#define NEED_ARG() \
  do {             \
    if (!v) usage(); \
    i++;           \
  } while (0)
    if (!strcmp(a, "--dir")) { NEED_ARG(); dir = v; }
    else if (!strcmp(a, "--link")) { NEED_ARG(); snprintf(s->link_path, sizeof s->link_path, "%s", v); }
    else if (!strcmp(a, "--control")) { NEED_ARG(); snprintf(s->control_path, sizeof s->control_path, "%s", v); }
    else if (!strcmp(a, "--speed")) { NEED_ARG(); s->speed = atof(v); if (!(s->speed > 0)) usage(); }
    else if (!strcmp(a, "--fast")) s->fast = 1;
    else if (!strcmp(a, "--paused")) s->paused = 1;
    else if (!strcmp(a, "--stop-at-us")) { NEED_ARG(); stop_at_us = atof(v); }
    else if (!strcmp(a, "--mv")) {
      NEED_ARG();
      if (sscanf(v, "%u,%u,%u", &s->adc_mv[0], &s->adc_mv[1], &s->adc_mv[2]) != 3) usage();
    }
    else if (!strcmp(a, "--record")) { NEED_ARG(); record = v; }
    else if (!strcmp(a, "--mcu")) { NEED_ARG(); mcu = v; }
    else if (!strcmp(a, "--clock-vector")) { NEED_ARG(); s->clock_vector = atoi(v); }
    else if (!strcmp(a, "--freq")) { NEED_ARG(); freq = (uint32_t)strtoul(v, NULL, 10); }
    else if (!strcmp(a, "--vcc")) { NEED_ARG(); vcc = (uint32_t)strtoul(v, NULL, 10); }
    else if (!strcmp(a, "--exit-on-stdin-eof")) s->exit_on_stdin_eof = 1;
    else if (!strcmp(a, "-v")) g_log_level++;
    else if (!strcmp(a, "-h") || !strcmp(a, "--help")) usage();
    else if (a[0] == '-') usage();
    else elf = a;
#undef NEED_ARG
  }
  if (!elf || !freq) usage();

  /* stdout is for the JSON line only: simavr and the Arduino core may print. */
  int json_fd = dup(STDOUT_FILENO);
  dup2(STDERR_FILENO, STDOUT_FILENO);
  avr_global_logger_set(logger);

  if (!dir && !s->control_path[0]) {
    snprintf(s->tmpdir, sizeof s->tmpdir, "/tmp/bricard-nano-XXXXXX");
    if (!mkdtemp(s->tmpdir)) die("mkdtemp: %s", strerror(errno));
    dir = s->tmpdir;
  }
  if (dir) {
    mkdir(dir, 0755);
    if (!s->link_path[0] &&
        snprintf(s->link_path, sizeof s->link_path, "%s/sensor", dir) >= (int)sizeof s->link_path) {
      die("--dir path too long");
    }
    if (!s->control_path[0] && snprintf(s->control_path, sizeof s->control_path, "%s/control.sock",
                                        dir) >= (int)sizeof s->control_path) {
      die("--dir path too long");
    }
  }
  if (record) {
    s->record = fopen(record, "wb");
    if (!s->record) die("cannot write %s: %s", record, strerror(errno));
  }
  s->tx = (ring_t){.buf = malloc(TX_RING), .size = TX_RING};
  s->rx = (ring_t){.buf = malloc(RX_RING), .size = RX_RING};
  if (!s->tx.buf || !s->rx.buf) die("out of memory");

  struct sigaction sa;
  memset(&sa, 0, sizeof sa);
  sa.sa_handler = on_signal; /* no SA_RESTART: poll returns EINTR */
  sigaction(SIGINT, &sa, NULL);
  sigaction(SIGTERM, &sa, NULL);
  signal(SIGPIPE, SIG_IGN);

  setup_avr(s, elf, mcu, freq, vcc);
  if (stop_at_us > 0) s->stop_at_cycle = (avr_cycle_count_t)(stop_at_us * 1e-6 * freq);
  open_pty(s);
  open_control(s);

  char line[2048];
  int len = snprintf(line, sizeof line,
                     "{\"sensor_port\": \"%s\", \"control\": \"%s\", \"pty\": \"%s\", "
                     "\"pid\": %d, \"mcu\": \"%s\", \"freq\": %u, \"firmware\": \"%s\"}\n",
                     s->link_path[0] ? s->link_path : s->pty_name, s->control_path, s->pty_name,
                     (int)getpid(), mcu, freq, elf);
  if (write(json_fd, line, (size_t)len) != len) die("cannot write the JSON line");
  close(json_fd);

  run_loop(s);

  for (int i = 0; i < MAX_CLIENTS; i++) {
    if (s->clients[i].fd >= 0) close(s->clients[i].fd);
  }
  close(s->listen_fd);
  unlink(s->control_path);
  if (s->link_path[0]) unlink(s->link_path);
  if (s->tmpdir[0]) rmdir(s->tmpdir);
  if (s->record) fclose(s->record);
  close(s->master);
  close(s->slave);
  avr_terminate(s->avr);
  fprintf(stderr, "nano_sim: stopped at %.3f us; %llu bytes out, %llu in, %llu dropped\n",
          sim_us(s), (unsigned long long)s->tx_bytes, (unsigned long long)s->rx_bytes,
          (unsigned long long)s->tx_dropped);
  return 0;
}
