/*
 * reference_controller: a shaking-table controller that speaks rtdsst's datagram
 * protocol (bridge/datagram.md), for tests and as the example a lab ports to its
 * real-time target. C11, libc and libm only; no rtdsst code.
 *
 * It runs a table and specimen model on its own clock:
 *   - the table: G(s) = num(s) / den(s), commanded acceleration in, platen
 *     acceleration out, with the platen velocity and displacement integrated, held
 *     command over each sample: exact zero-order-hold discretisation;
 *   - the specimen: a shear chain (masses, storey stiffnesses and dampings), or
 *     lumped masses with any stiffness and damping matrices (a tree of springs,
 *     modal damping, a model from files), on the platen, driven by the platen
 *     acceleration linear over each sample: exact first-order-hold discretisation.
 * Both by the matrix exponential, computed here (scaling and squaring of a Taylor
 * series), once at start.
 *
 * Clocks (--clock):
 *   rtdsst      answer each command at once: sample k computed with command k;
 *   controller  start ticking at command 0; at tick m (T0 + m dt, m >= 1) compute
 *               sample m-1 with the newest command of step <= m-1 and send it.
 * Its own watchdog: no command for --watchdog periods while running ramps the
 * table to rest (minimum-jerk stop of velocity and acceleration over --ramp-time),
 * sending the ramp samples with the RAMPING status bit, then waits for a new
 * command 0. So must a lab's controller.
 *
 * Faults to inject (each once): --drop, --delay, --duplicate, --reorder, --stop,
 * --malformed, and channel faults --dead, --nan, --saturate. Run with --help.
 * SIGINT or SIGTERM: the commands already queued are still handled, then one line
 * "summary steps=... commands=..." on stdout, and exit.
 */
#define _GNU_SOURCE /* sched_setaffinity, CPU_SET: placement like a real-time target's */

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <sched.h>
#include <netinet/in.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define MAXN 40        /* largest state of a discretised block */
#define MAXF 48        /* fields in a layout */
#define MAXDOF 16      /* specimen DOFs */
#define MAXDG 512      /* bytes of a datagram */
#define QUEUE 256      /* datagrams waiting to be sent (delay fault) */

/* Status bits, as bridge/datagram.md. */
#define CMD_ARMED 1u
#define CMD_RAMP 2u
#define CMD_FINAL 4u
#define ST_ENABLED 1u
#define ST_RAMPING 2u
#define ST_TRIPPED 4u
#define ST_HELD 8u
#define ST_LIMITED 16u

/* ------------------------------------------------------------------ matrices */

typedef struct { int n; double a[MAXN * MAXN]; } Mat;

static void mat_zero(Mat *m, int n) { m->n = n; memset(m->a, 0, sizeof m->a); }
#define AT(m, i, j) ((m)->a[(i) * MAXN + (j)])

static void mat_mul(const Mat *x, const Mat *y, Mat *out) {
  Mat r;
  mat_zero(&r, x->n);
  for (int i = 0; i < x->n; ++i)
    for (int k = 0; k < x->n; ++k) {
      double xi = AT(x, i, k);
      if (xi == 0.0) continue;
      for (int j = 0; j < x->n; ++j) AT(&r, i, j) += xi * AT(y, k, j);
    }
  *out = r;
}

/* e^A by scaling and squaring: ||A/2^s||_1 <= 1/4, Taylor series to 24 terms
 * (truncation below 1e-30 relative), then s squarings. */
static void mat_exp(const Mat *a, Mat *out) {
  int n = a->n;
  double norm = 0.0;
  for (int j = 0; j < n; ++j) {
    double col = 0.0;
    for (int i = 0; i < n; ++i) col += fabs(AT(a, i, j));
    if (col > norm) norm = col;
  }
  int s = 0;
  while (norm > 0.25) { norm *= 0.5; ++s; }
  Mat x = *a, term, sum;
  double scale = ldexp(1.0, -s);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) AT(&x, i, j) *= scale;
  mat_zero(&sum, n);
  mat_zero(&term, n);
  for (int i = 0; i < n; ++i) AT(&sum, i, i) = AT(&term, i, i) = 1.0;
  for (int k = 1; k <= 24; ++k) {
    mat_mul(&term, &x, &term);
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) {
        AT(&term, i, j) /= k;
        AT(&sum, i, j) += AT(&term, i, j);
      }
  }
  for (int k = 0; k < s; ++k) mat_mul(&sum, &sum, &sum);
  *out = sum;
}

/* ------------------------------------------------------------------ the plant */

typedef struct {
  /* table: state [x (nt); platen velocity; platen displacement] */
  int nt, mt;
  double phi[MAXN][MAXN], gam[MAXN], ct[MAXN], dt_direct;
  double xt[MAXN];
  /* specimen: state [q (ne); q_dot (ne)] */
  int ne, ms;
  double ad[MAXN][MAXN], g0[MAXN], g1[MAXN];
  double xs[MAXN];
  double mass[MAXDOF], k[MAXDOF], c[MAXDOF];
  int full;                      /* K and C given as matrices (kk, cc), not a chain's springs */
  double kk[MAXDOF][MAXDOF], cc[MAXDOF][MAXDOF];
  double a_prev;                 /* platen acceleration at the end of the last sample */
  double out_a[MAXDOF], out_q[MAXDOF];
  double a_table, v_table, x_table, base_shear;
} Plant;

/* kmat, cmat: row-major ne x ne stiffness and damping matrices, or NULL for the chain of stiff, damp. */
static int plant_init(Plant *p, const double *num, int nnum, const double *den, int nden, const double *mass,
                      const double *stiff, const double *damp, const double *kmat, const double *cmat, int ne,
                      double dt) {
  memset(p, 0, sizeof *p);
  int n = nden - 1;
  if (n < 1 || nnum > nden || den[0] == 0.0 || ne < 1 || ne > MAXDOF || n + 3 > MAXN || 2 * ne + 2 > MAXN)
    return -1;
  /* Normalised variable sigma = s / w0 keeps the companion matrix's entries near 1. */
  double a[MAXN] = {0}, b[MAXN] = {0};
  for (int i = 0; i <= n; ++i) a[i] = den[i] / den[0];
  for (int i = 0; i < nnum; ++i) b[n + 1 - nnum + i] = num[i] / den[0];
  double w0 = pow(fabs(a[n]), 1.0 / n);
  if (!(w0 > 0.0)) w0 = 1.0;
  double wp = 1.0;
  for (int i = 1; i <= n; ++i) { wp *= w0; a[i] /= wp; b[i] /= wp; }
  /* controllable canonical form in sigma, then A = w0 A', B = w0 B' */
  int m = n + 2;
  Mat big;
  mat_zero(&big, m + 1);
  for (int j = 0; j < n; ++j) AT(&big, 0, j) = -a[j + 1] * w0;
  for (int i = 1; i < n; ++i) AT(&big, i, i - 1) = w0;
  AT(&big, 0, m) = w0; /* B */
  p->dt_direct = b[0];
  for (int j = 0; j < n; ++j) p->ct[j] = b[j + 1] - b[0] * a[j + 1];
  for (int j = 0; j < n; ++j) AT(&big, n, j) = p->ct[j]; /* v' = C x + D u */
  AT(&big, n, m) = p->dt_direct;
  AT(&big, n + 1, n) = 1.0; /* d' = v */
  for (int i = 0; i < m + 1; ++i)
    for (int j = 0; j < m + 1; ++j) AT(&big, i, j) *= dt;
  Mat e;
  mat_exp(&big, &e);
  p->nt = n;
  p->mt = m;
  for (int i = 0; i < m; ++i) {
    for (int j = 0; j < m; ++j) p->phi[i][j] = AT(&e, i, j);
    p->gam[i] = AT(&e, i, m);
  }
  /* specimen: x = [q; q_dot], x' = A x + B a_base, B = [0; -1] (relative coordinates) */
  int N = 2 * ne;
  Mat kk, cc, fe;
  mat_zero(&kk, ne);
  mat_zero(&cc, ne);
  p->full = kmat != NULL;
  for (int i = 0; i < ne && p->full; ++i) {
    p->mass[i] = mass[i];
    if (!(mass[i] > 0.0)) return -1;
    for (int j = 0; j < ne; ++j) {
      AT(&kk, i, j) = p->kk[i][j] = kmat[i * ne + j];
      AT(&cc, i, j) = p->cc[i][j] = cmat[i * ne + j];
    }
  }
  for (int i = 0; i < ne && !p->full; ++i) {
    p->mass[i] = mass[i];
    p->k[i] = stiff[i];
    p->c[i] = damp[i];
    if (!(mass[i] > 0.0) || !(stiff[i] > 0.0) || damp[i] < 0.0) return -1;
    /* spring i joins DOF i to DOF i-1 (the first to the base) */
    AT(&kk, i, i) += stiff[i];
    AT(&cc, i, i) += damp[i];
    if (i > 0) {
      AT(&kk, i - 1, i - 1) += stiff[i];
      AT(&kk, i, i - 1) -= stiff[i];
      AT(&kk, i - 1, i) -= stiff[i];
      AT(&cc, i - 1, i - 1) += damp[i];
      AT(&cc, i, i - 1) -= damp[i];
      AT(&cc, i - 1, i) -= damp[i];
    }
  }
  Mat E;
  mat_zero(&E, N + 2);
  for (int i = 0; i < ne; ++i) {
    AT(&E, i, ne + i) = dt;
    for (int j = 0; j < ne; ++j) {
      AT(&E, ne + i, j) = -AT(&kk, i, j) / mass[i] * dt;
      AT(&E, ne + i, ne + j) = -AT(&cc, i, j) / mass[i] * dt;
    }
    AT(&E, ne + i, N) = -dt; /* B h */
  }
  AT(&E, N, N + 1) = 1.0;
  mat_exp(&E, &fe);
  p->ne = ne;
  p->ms = N;
  for (int i = 0; i < N; ++i) {
    for (int j = 0; j < N; ++j) p->ad[i][j] = AT(&fe, i, j);
    p->g1[i] = AT(&fe, i, N + 1);
    p->g0[i] = AT(&fe, i, N) - p->g1[i];
  }
  return 0;
}

static void plant_reset(Plant *p) {
  memset(p->xt, 0, sizeof p->xt);
  memset(p->xs, 0, sizeof p->xs);
  memset(p->out_a, 0, sizeof p->out_a);
  memset(p->out_q, 0, sizeof p->out_q);
  p->a_prev = p->a_table = p->v_table = p->x_table = p->base_shear = 0.0;
}

/* One sample with the acceleration command u held over it. */
static void plant_step(Plant *p, double u) {
  double x[MAXN];
  int m = p->mt, n = p->nt;
  for (int i = 0; i < m; ++i) {
    double s = p->gam[i] * u;
    for (int j = 0; j < m; ++j) s += p->phi[i][j] * p->xt[j];
    x[i] = s;
  }
  memcpy(p->xt, x, sizeof(double) * m);
  double a_end = p->dt_direct * u;
  for (int j = 0; j < n; ++j) a_end += p->ct[j] * p->xt[j];
  int N = p->ms, ne = p->ne;
  for (int i = 0; i < N; ++i) {
    double s = p->g0[i] * p->a_prev + p->g1[i] * a_end;
    for (int j = 0; j < N; ++j) s += p->ad[i][j] * p->xs[j];
    x[i] = s;
  }
  memcpy(p->xs, x, sizeof(double) * N);
  p->a_prev = a_end;
  p->a_table = a_end;
  p->v_table = p->xt[n];
  p->x_table = p->xt[n + 1];
  double shear = 0.0;
  for (int i = 0; i < ne; ++i) {
    /* absolute acceleration = -(K q + C q_dot)_i / m_i */
    double f = 0.0;
    if (p->full) {
      for (int j = 0; j < ne; ++j) f += p->kk[i][j] * p->xs[j] + p->cc[i][j] * p->xs[ne + j];
    } else {
      f = p->k[i] * p->xs[i] + p->c[i] * p->xs[ne + i];
      if (i + 1 < ne) f -= p->k[i + 1] * (p->xs[i + 1] - p->xs[i]) + p->c[i + 1] * (p->xs[ne + i + 1] - p->xs[ne + i]);
      if (i > 0) f -= p->k[i] * p->xs[i - 1] + p->c[i] * p->xs[ne + i - 1];
    }
    p->out_a[i] = -f / p->mass[i];
    p->out_q[i] = p->xs[i];
    shear += p->mass[i] * p->out_a[i];
  }
  p->base_shear = shear;
}

/* ------------------------------------------------------------------ layouts */

enum Type { T_I16, T_U16, T_I32, T_U32, T_I64, T_U64, T_F32, T_F64 };
static const char *TYPE_NAMES[] = {"i16", "u16", "i32", "u32", "i64", "u64", "f32", "f64"};
static const int TYPE_SIZE[] = {2, 2, 4, 4, 8, 8, 4, 8};

/* What a field carries (command and sensor vocabularies, then the channels). */
enum Kind {
  K_MAGIC, K_VERSION, K_STATUS, K_STEP, K_COMMAND_STEP, K_SAMPLE_TIME, K_ACCELERATION, K_VELOCITY,
  K_DISPLACEMENT, K_SPARE, K_CHANNEL
};
static const char *KIND_NAMES[] = {"magic", "version", "status", "step", "command_step", "sample_time",
                                   "acceleration", "velocity", "displacement", "spare"};
/* Channels: the physical quantities this controller measures. */
static const char *CHANNEL_NAMES[] = {"a_table", "a1", "a2", "a3", "a4", "a5", "d1", "d2", "d3", "d4", "d5",
                                      "x_table", "v_table", "base_shear"};
enum { N_CHANNELS = 14 };

typedef struct {
  int kind, channel, type, big;
  uint64_t value; /* magic, version */
  double gain, offset;
  int offset_bytes;
} Field;

typedef struct { int n, size; Field f[MAXF]; } Layout;

static const char *DEFAULT_COMMAND =
    "magic:u32:le:1128551506,version:u16:le:1,status:u16:le,step:u32:le,spare:u32:le,sample_time:f64:le,"
    "acceleration:f64:le,velocity:f64:le,displacement:f64:le";
static const char *DEFAULT_SENSORS =
    "magic:u32:le:1396986962,version:u16:le:1,status:u16:le,step:u32:le,command_step:u32:le,sample_time:f64:le,"
    "a_table:f64:le,a1:f64:le,a2:f64:le,a3:f64:le,a4:f64:le,a5:f64:le,x_table:f64:le,v_table:f64:le";

static int parse_layout(const char *text, Layout *lay, char *err, size_t errlen) {
  char buf[4096];
  if (strlen(text) >= sizeof buf) { snprintf(err, errlen, "layout too long"); return -1; }
  strcpy(buf, text);
  lay->n = lay->size = 0;
  char *save = NULL;
  for (char *item = strtok_r(buf, ",", &save); item; item = strtok_r(NULL, ",", &save)) {
    if (lay->n >= MAXF) { snprintf(err, errlen, "more than %d fields", MAXF); return -1; }
    char *parts[6] = {0};
    int np = 0;
    char *s2 = NULL;
    for (char *p = strtok_r(item, ":", &s2); p && np < 6; p = strtok_r(NULL, ":", &s2)) parts[np++] = p;
    if (np < 3) { snprintf(err, errlen, "field '%s': expected name:type:order", item); return -1; }
    Field *f = &lay->f[lay->n];
    memset(f, 0, sizeof *f);
    f->gain = 1.0;
    f->kind = -1;
    f->channel = -1;
    for (int k = 0; k < K_CHANNEL; ++k)
      if (!strcmp(parts[0], KIND_NAMES[k])) f->kind = k;
    for (int c = 0; c < N_CHANNELS; ++c)
      if (!strcmp(parts[0], CHANNEL_NAMES[c])) { f->kind = K_CHANNEL; f->channel = c; }
    if (f->kind < 0) { snprintf(err, errlen, "unknown field name '%s'", parts[0]); return -1; }
    f->type = -1;
    for (int t = 0; t < 8; ++t)
      if (!strcmp(parts[1], TYPE_NAMES[t])) f->type = t;
    if (f->type < 0) { snprintf(err, errlen, "field '%s': unknown type '%s'", parts[0], parts[1]); return -1; }
    if (!strcmp(parts[2], "le")) f->big = 0;
    else if (!strcmp(parts[2], "be")) f->big = 1;
    else { snprintf(err, errlen, "field '%s': byte order '%s', expected le or be", parts[0], parts[2]); return -1; }
    if (f->kind == K_MAGIC || f->kind == K_VERSION) {
      if (np < 4) { snprintf(err, errlen, "field '%s' needs its value", parts[0]); return -1; }
      f->value = strtoull(parts[3], NULL, 0);
    } else if (np >= 5) {
      f->gain = strtod(parts[3], NULL);
      f->offset = strtod(parts[4], NULL);
      if (f->gain == 0.0) { snprintf(err, errlen, "field '%s': gain 0", parts[0]); return -1; }
    }
    f->offset_bytes = lay->size;
    lay->size += TYPE_SIZE[f->type];
    lay->n++;
  }
  if (lay->size > MAXDG) { snprintf(err, errlen, "datagram of %d bytes, at most %d", lay->size, MAXDG); return -1; }
  return 0;
}

static void put_bytes(uint8_t *dst, uint64_t bits, int size, int big) {
  for (int i = 0; i < size; ++i) dst[big ? size - 1 - i : i] = (uint8_t)(bits >> (8 * i));
}

static uint64_t get_bytes(const uint8_t *src, int size, int big) {
  uint64_t bits = 0;
  for (int i = 0; i < size; ++i) bits |= (uint64_t)src[big ? size - 1 - i : i] << (8 * i);
  return bits;
}

/* Write a number as the field's type (integers rounded and clipped to the type). */
static void put_value(uint8_t *dg, const Field *f, double x) {
  uint8_t *dst = dg + f->offset_bytes;
  int size = TYPE_SIZE[f->type];
  if (f->type == T_F32) {
    float v = (float)x;
    uint32_t b;
    memcpy(&b, &v, 4);
    put_bytes(dst, b, 4, f->big);
  } else if (f->type == T_F64) {
    uint64_t b;
    memcpy(&b, &x, 8);
    put_bytes(dst, b, 8, f->big);
  } else {
    int is_signed = f->type == T_I16 || f->type == T_I32 || f->type == T_I64;
    int bits = 8 * size;
    double lo = is_signed ? -ldexp(1.0, bits - 1) : 0.0;
    double hi = is_signed ? ldexp(1.0, bits - 1) - 1.0 : ldexp(1.0, bits) - 1.0;
    double r = isfinite(x) ? nearbyint(x) : 0.0;
    if (r < lo) r = lo;
    if (r > hi) r = hi;
    uint64_t b = is_signed ? (uint64_t)(int64_t)r : (uint64_t)r;
    put_bytes(dst, b, size, f->big);
  }
}

/* Write an integer word modulo its type's range (step counters wrap). */
static void put_word(uint8_t *dg, const Field *f, uint64_t w) {
  put_bytes(dg + f->offset_bytes, w, TYPE_SIZE[f->type], f->big);
}

static double get_value(const uint8_t *dg, const Field *f) {
  int size = TYPE_SIZE[f->type];
  uint64_t b = get_bytes(dg + f->offset_bytes, size, f->big);
  switch (f->type) {
    case T_F32: { uint32_t u = (uint32_t)b; float v; memcpy(&v, &u, 4); return v; }
    case T_F64: { double v; memcpy(&v, &b, 8); return v; }
    case T_I16: return (int16_t)b;
    case T_I32: return (int32_t)b;
    case T_I64: return (double)(int64_t)b;
    default: return (double)b;
  }
}

static uint64_t get_word(const uint8_t *dg, const Field *f) {
  return get_bytes(dg + f->offset_bytes, TYPE_SIZE[f->type], f->big);
}

/* ------------------------------------------------------------------ options */

typedef struct { long step, count, micros; int on; } Fault;

typedef struct {
  const char *bind;
  int port;
  double rate;
  int controller_clock;
  Layout cmd, sen;
  double num[16], den[16], mass[MAXDOF], stiff[MAXDOF], damp[MAXDOF];
  double kmat[MAXDOF * MAXDOF], cmat[MAXDOF * MAXDOF];
  int nnum, nden, nmass, nstiff, ndamp, nkmat, ncmat;
  long watchdog;
  double ramp_time, accel_limit, stroke, velocity_limit, noise, max_seconds;
  int priority, cpu; /* SCHED_FIFO priority (0: the normal policy) and the core to run on (-1: any) */
  unsigned long long seed;
  Fault drop, delay, duplicate, reorder, stop, malformed;
  char malformed_kind[16];
  int dead, nan_channel, saturate;
  double bias[N_CHANNELS], channel_noise[N_CHANNELS];
  int verbose;
} Options;

static void usage(FILE *out) {
  fprintf(out,
    "usage: reference_controller [options]\n"
    "A shaking-table controller for rtdsst's UDP link (bridge/datagram.md): table G(s) and a shear\n"
    "specimen, discretised exactly, on its own clock; its own watchdog; fault injection.\n\n"
    "  --bind ADDR          address to receive commands on (default 127.0.0.1)\n"
    "  --port P             UDP port (default 25000; 0: any free port, printed on the ready line)\n"
    "  --rate HZ            controller rate (default 1000)\n"
    "  --clock C            rtdsst (answer each command) or controller (own ticks) (default rtdsst)\n"
    "  --command-layout S   layout of the datagram received, name:type:order[:value|:gain:offset],...\n"
    "  --sensor-layout S    layout of the datagram sent (channels named a_table, a1.., d1.., x_table,\n"
    "                       v_table, base_shear)\n"
    "  --print-layouts      print the default layouts and exit\n"
    "  --table-num LIST, --table-den LIST    G(s) coefficients, descending powers (default: nominal)\n"
    "  --mass LIST, --stiffness LIST, --damping LIST   specimen, bottom DOF first (default: 5-DOF)\n"
    "  --stiffness-matrix LIST, --damping-matrix LIST   instead of --stiffness and --damping: K and C,\n"
    "                       row by row (n x n values for the n masses: a tree, modal damping, files)\n"
    "  --watchdog N         periods without a command before the ramp-down (default 50)\n"
    "  --ramp-time S        ramp-down time (default 0.5)\n"
    "  --accel-limit A      commands clipped to +-A m/s^2 (default 40)\n"
    "  --stroke X, --velocity-limit V   the table trips beyond them (default 0.25 m, 1 m/s)\n"
    "  --noise RMS          Gaussian noise on the accelerations, m/s^2 (default 0); --seed N\n"
    "  --bias NAME:VALUE    a constant added to one channel\n"
    "  --channel-noise NAME:RMS   Gaussian noise on one channel, in its unit\n"
    "  --drop K[:N]         do not send samples K..K+N-1\n"
    "  --delay K:N:US       send samples K..K+N-1 US microseconds late\n"
    "  --duplicate K[:N]    send samples K..K+N-1 twice\n"
    "  --reorder K          send sample K after sample K+1\n"
    "  --stop K             from sample K on, send nothing and ignore every command\n"
    "  --malformed K:KIND   sample K malformed: length, magic, version or nan\n"
    "  --dead NAME, --nan NAME, --saturate NAME   a channel stuck at raw 0, NaN, or its top code\n"
    "  --priority P         run at SCHED_FIFO priority P, as a real-time target would (default 0: normal)\n"
    "  --cpu N              run on core N only (default: any)\n"
    "  --max-seconds S      exit after S seconds (default 600)\n"
    "  --verbose            one line per event on stdout\n");
}

static int parse_list(const char *s, double *out, int max) {
  int n = 0;
  char *end;
  while (*s && n < max) {
    out[n++] = strtod(s, &end);
    if (end == s) return -1;
    s = *end == ',' ? end + 1 : end;
  }
  return n;
}

static int channel_index(const char *name) {
  for (int c = 0; c < N_CHANNELS; ++c)
    if (!strcmp(name, CHANNEL_NAMES[c])) return c;
  return -1;
}

static int parse_fault(const char *s, Fault *f, int need) {
  long v[3] = {0, 1, 0};
  int n = 0;
  char *end;
  while (*s && n < 3) {
    v[n++] = strtol(s, &end, 10);
    if (end == s) return -1;
    s = *end == ':' ? end + 1 : end;
  }
  if (n < need) return -1;
  f->step = v[0];
  f->count = v[1];
  f->micros = v[2];
  f->on = 1;
  return 0;
}

static int in_fault(const Fault *f, long k) { return f->on && k >= f->step && k < f->step + f->count; }

static void die(const char *what) {
  fprintf(stderr, "reference_controller: %s\n", what);
  exit(2);
}

static void parse_options(int argc, char **argv, Options *o) {
  static const double NUM[] = {2.611e8}, DEN[] = {1.0, 913.6, 9.525e4, 1.245e7, 2.613e8};
  static const double MASS[] = {1700.0, 1700.0, 1700.0, 1540.0, 90.0};
  static const double STIFF[] = {2423080.0, 3833120.0, 3833120.0, 3833120.0, 93046.0};
  static const double DAMP[] = {4463.0, 7061.0, 7061.0, 7061.0, 42.0};
  char err[256];
  memset(o, 0, sizeof *o);
  o->bind = "127.0.0.1";
  o->port = 25000;
  o->rate = 1000.0;
  o->watchdog = 50;
  o->ramp_time = 0.5;
  o->accel_limit = 40.0;
  o->stroke = 0.25;
  o->velocity_limit = 1.0;
  o->max_seconds = 600.0;
  o->cpu = -1;
  o->seed = 1;
  o->dead = o->nan_channel = o->saturate = -1;
  o->nnum = 1; memcpy(o->num, NUM, sizeof NUM);
  o->nden = 5; memcpy(o->den, DEN, sizeof DEN);
  o->nmass = o->nstiff = o->ndamp = 5;
  memcpy(o->mass, MASS, sizeof MASS);
  memcpy(o->stiff, STIFF, sizeof STIFF);
  memcpy(o->damp, DAMP, sizeof DAMP);
  const char *cmd = DEFAULT_COMMAND, *sen = DEFAULT_SENSORS;
  for (int i = 1; i < argc; ++i) {
    const char *a = argv[i];
    const char *v = i + 1 < argc ? argv[i + 1] : NULL;
#define TAKE() do { if (!v) { fprintf(stderr, "reference_controller: %s needs a value\n", a); exit(2); } ++i; } while (0)
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) { usage(stdout); exit(0); }
    else if (!strcmp(a, "--print-layouts")) { printf("command %s\nsensors %s\n", DEFAULT_COMMAND, DEFAULT_SENSORS); exit(0); }
    else if (!strcmp(a, "--verbose")) o->verbose = 1;
    else if (!strcmp(a, "--bind")) { TAKE(); o->bind = v; }
    else if (!strcmp(a, "--port")) { TAKE(); o->port = atoi(v); }
    else if (!strcmp(a, "--rate")) { TAKE(); o->rate = strtod(v, NULL); }
    else if (!strcmp(a, "--clock")) {
      TAKE();
      if (!strcmp(v, "controller")) o->controller_clock = 1;
      else if (strcmp(v, "rtdsst")) die("--clock: expected rtdsst or controller");
    }
    else if (!strcmp(a, "--command-layout")) { TAKE(); cmd = v; }
    else if (!strcmp(a, "--sensor-layout")) { TAKE(); sen = v; }
    else if (!strcmp(a, "--table-num")) { TAKE(); o->nnum = parse_list(v, o->num, 16); }
    else if (!strcmp(a, "--table-den")) { TAKE(); o->nden = parse_list(v, o->den, 16); }
    else if (!strcmp(a, "--mass")) { TAKE(); o->nmass = parse_list(v, o->mass, MAXDOF); }
    else if (!strcmp(a, "--stiffness")) { TAKE(); o->nstiff = parse_list(v, o->stiff, MAXDOF); }
    else if (!strcmp(a, "--damping")) { TAKE(); o->ndamp = parse_list(v, o->damp, MAXDOF); }
    else if (!strcmp(a, "--stiffness-matrix")) { TAKE(); o->nkmat = parse_list(v, o->kmat, MAXDOF * MAXDOF); }
    else if (!strcmp(a, "--damping-matrix")) { TAKE(); o->ncmat = parse_list(v, o->cmat, MAXDOF * MAXDOF); }
    else if (!strcmp(a, "--watchdog")) { TAKE(); o->watchdog = atol(v); }
    else if (!strcmp(a, "--ramp-time")) { TAKE(); o->ramp_time = strtod(v, NULL); }
    else if (!strcmp(a, "--accel-limit")) { TAKE(); o->accel_limit = strtod(v, NULL); }
    else if (!strcmp(a, "--stroke")) { TAKE(); o->stroke = strtod(v, NULL); }
    else if (!strcmp(a, "--velocity-limit")) { TAKE(); o->velocity_limit = strtod(v, NULL); }
    else if (!strcmp(a, "--noise")) { TAKE(); o->noise = strtod(v, NULL); }
    else if (!strcmp(a, "--seed")) { TAKE(); o->seed = strtoull(v, NULL, 10); }
    else if (!strcmp(a, "--max-seconds")) { TAKE(); o->max_seconds = strtod(v, NULL); }
    else if (!strcmp(a, "--priority")) { TAKE(); o->priority = atoi(v); }
    else if (!strcmp(a, "--cpu")) { TAKE(); o->cpu = atoi(v); }
    else if (!strcmp(a, "--bias") || !strcmp(a, "--channel-noise")) {
      TAKE();
      char name[32];
      const char *colon = strchr(v, ':');
      if (!colon || colon - v >= (long)sizeof name) die("--bias, --channel-noise: expected NAME:VALUE");
      memcpy(name, v, colon - v);
      name[colon - v] = 0;
      int c = channel_index(name);
      if (c < 0) die("--bias, --channel-noise: unknown channel");
      (!strcmp(a, "--bias") ? o->bias : o->channel_noise)[c] = strtod(colon + 1, NULL);
    }
    else if (!strcmp(a, "--drop")) { TAKE(); if (parse_fault(v, &o->drop, 1)) die("--drop: expected K[:N]"); }
    else if (!strcmp(a, "--delay")) { TAKE(); if (parse_fault(v, &o->delay, 3)) die("--delay: expected K:N:US"); }
    else if (!strcmp(a, "--duplicate")) { TAKE(); if (parse_fault(v, &o->duplicate, 1)) die("--duplicate: expected K[:N]"); }
    else if (!strcmp(a, "--reorder")) { TAKE(); if (parse_fault(v, &o->reorder, 1)) die("--reorder: expected K"); }
    else if (!strcmp(a, "--stop")) { TAKE(); if (parse_fault(v, &o->stop, 1)) die("--stop: expected K"); o->stop.count = 1L << 40; }
    else if (!strcmp(a, "--malformed")) {
      TAKE();
      const char *colon = strchr(v, ':');
      char *end;
      o->malformed.step = strtol(v, &end, 10);
      if (!colon || end != colon) die("--malformed: expected K:KIND");
      o->malformed.on = 1;
      snprintf(o->malformed_kind, sizeof o->malformed_kind, "%s", colon + 1);
      if (strcmp(o->malformed_kind, "length") && strcmp(o->malformed_kind, "magic") &&
          strcmp(o->malformed_kind, "version") && strcmp(o->malformed_kind, "nan"))
        die("--malformed: KIND is length, magic, version or nan");
      o->malformed.count = 1;
    }
    else if (!strcmp(a, "--dead")) { TAKE(); if ((o->dead = channel_index(v)) < 0) die("--dead: unknown channel"); }
    else if (!strcmp(a, "--nan")) { TAKE(); if ((o->nan_channel = channel_index(v)) < 0) die("--nan: unknown channel"); }
    else if (!strcmp(a, "--saturate")) { TAKE(); if ((o->saturate = channel_index(v)) < 0) die("--saturate: unknown channel"); }
    else { fprintf(stderr, "reference_controller: unknown option %s (see --help)\n", a); exit(2); }
#undef TAKE
  }
  if (!(o->rate >= 10.0 && o->rate <= 20000.0)) die("--rate: expected 10 to 20000 Hz");
  if (o->port < 0 || o->port > 65535) die("--port: expected 0 (any free port) to 65535");
  int matrices = o->nkmat || o->ncmat;
  if (o->nnum < 1 || o->nden < 2 || o->nmass < 1 || (!matrices && (o->nmass != o->nstiff || o->nmass != o->ndamp)))
    die("model: --table-num/--table-den need coefficients, --mass/--stiffness/--damping equal lengths");
  if (matrices && (o->nkmat != o->nmass * o->nmass || o->ncmat != o->nmass * o->nmass))
    die("model: --stiffness-matrix and --damping-matrix need n x n values each for the n --mass values");
  if (parse_layout(cmd, &o->cmd, err, sizeof err)) { fprintf(stderr, "reference_controller: --command-layout: %s\n", err); exit(2); }
  if (parse_layout(sen, &o->sen, err, sizeof err)) { fprintf(stderr, "reference_controller: --sensor-layout: %s\n", err); exit(2); }
}

/* ------------------------------------------------------------------ the controller */

typedef struct { int64_t due; int len; struct sockaddr_in to; uint8_t data[MAXDG]; } Outgoing;

typedef struct {
  Options *o;
  Plant plant;
  int sock;
  struct sockaddr_in peer;
  int have_peer;
  int64_t period_ns;
  /* run state */
  enum { IDLE, RUN, RAMP } state;
  long step;            /* next sample to compute */
  long last_cmd_step;   /* newest command received */
  double cmd_acc;       /* its acceleration */
  long cmd_applied_step;
  int64_t last_cmd_ns;
  int tripped;
  unsigned status_extra;
  /* commanded state (double integral of the applied commands) for the ramp and the target check */
  double xc, vc, ac;
  /* ramp */
  long ramp_j, ramp_n, ramp_cmd_n;
  double ramp_c3, ramp_c4, ramp_v0, ramp_a0;
  /* output */
  Outgoing queue[QUEUE];
  int nqueue;
  uint8_t reorder_buf[MAXDG];
  int reorder_len;
  int stopped;
  /* random numbers */
  uint64_t rng;
  /* counts */
  long commands, bad_commands, duplicate_commands, late_commands, sent, samples, watchdog_ramps, limited, trips;
  double max_target_error;
} Controller;

static volatile sig_atomic_t g_quit = 0;
static void on_signal(int sig) { (void)sig; g_quit = 1; }

static int64_t now_ns(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (int64_t)t.tv_sec * 1000000000LL + t.tv_nsec;
}

static void sleep_until(int64_t t) {
  struct timespec ts = {(time_t)(t / 1000000000LL), (long)(t % 1000000000LL)};
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR && !g_quit) {}
}

static double gaussian(Controller *c) {
  /* splitmix64 and Box-Muller: reproducible noise without a library */
  double u[2];
  for (int i = 0; i < 2; ++i) {
    uint64_t z = (c->rng += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    z ^= z >> 31;
    u[i] = ((z >> 11) + 0.5) * (1.0 / 9007199254740992.0);
  }
  return sqrt(-2.0 * log(u[0])) * cos(6.283185307179586 * u[1]);
}

static void event(Controller *c, const char *fmt, ...) {
  if (!c->o->verbose) return;
  va_list args;
  va_start(args, fmt);
  vprintf(fmt, args);
  va_end(args);
  printf("\n");
  fflush(stdout);
}

static void send_now(Controller *c, const uint8_t *data, int len) {
  if (!c->have_peer) return;
  if (sendto(c->sock, data, len, 0, (struct sockaddr *)&c->peer, sizeof c->peer) == len) c->sent++;
}

static void enqueue(Controller *c, const uint8_t *data, int len, int64_t due) {
  if (c->nqueue >= QUEUE) return;
  Outgoing *q = &c->queue[c->nqueue++];
  q->due = due;
  q->len = len;
  memcpy(q->data, data, len);
}

static void flush_queue(Controller *c, int64_t now) {
  int j = 0;
  for (int i = 0; i < c->nqueue; ++i) {
    if (c->queue[i].due <= now) send_now(c, c->queue[i].data, c->queue[i].len);
    else c->queue[j++] = c->queue[i];
  }
  c->nqueue = j;
}

/* Build sample `k` from the plant and send it through the fault injection. The faults of
 * the link (stop, drop, delay, duplicate, reorder, malformed) act on the samples of a
 * running test only, numbered from its command 0: never on a ramp-down's. */
static void emit_sample(Controller *c, long k, long command_step, unsigned status) {
  Options *o = c->o;
  Plant *p = &c->plant;
  const int live = c->state == RUN;
  if (live && in_fault(&o->stop, k)) {
    if (!c->stopped) event(c, "stop: silent from sample %ld", k);
    c->stopped = 1;
    return;
  }
  double values[N_CHANNELS];
  values[0] = p->a_table;
  for (int i = 0; i < 5; ++i) {
    values[1 + i] = i < p->ne ? p->out_a[i] : 0.0;
    values[6 + i] = i < p->ne ? p->out_q[i] : 0.0;
  }
  values[11] = p->x_table;
  values[12] = p->v_table;
  values[13] = p->base_shear;
  if (o->noise > 0.0)
    for (int i = 0; i < 6; ++i) values[i] += o->noise * gaussian(c);
  for (int i = 0; i < N_CHANNELS; ++i) {
    if (o->channel_noise[i] > 0.0) values[i] += o->channel_noise[i] * gaussian(c);
    values[i] += o->bias[i];
  }
  int malformed = live && in_fault(&o->malformed, k);
  uint8_t dg[MAXDG];
  memset(dg, 0, sizeof dg);
  for (int i = 0; i < o->sen.n; ++i) {
    const Field *f = &o->sen.f[i];
    switch (f->kind) {
      case K_MAGIC: put_word(dg, f, f->value + (malformed && !strcmp(o->malformed_kind, "magic"))); break;
      case K_VERSION: put_word(dg, f, f->value + (malformed && !strcmp(o->malformed_kind, "version"))); break;
      case K_STATUS: put_word(dg, f, status); break;
      case K_STEP: put_word(dg, f, (uint64_t)k); break;
      case K_COMMAND_STEP: put_word(dg, f, (uint64_t)command_step); break;
      case K_SAMPLE_TIME:
        if (f->type == T_F32 || f->type == T_F64) put_value(dg, f, k / o->rate);
        else put_word(dg, f, (uint64_t)k * (uint64_t)c->period_ns);
        break;
      case K_CHANNEL: {
        double x = (values[f->channel] - f->offset) / f->gain;
        if (f->channel == o->dead) x = 0.0;
        if (f->channel == o->nan_channel || (malformed && !strcmp(o->malformed_kind, "nan") && f->channel == 0))
          x = NAN;
        if (f->channel == o->saturate) x = 1e300; /* an integer channel clips to its top code */
        put_value(dg, f, x);
        break;
      }
      default: break; /* spare: zero */
    }
  }
  int len = o->sen.size;
  if (malformed && !strcmp(o->malformed_kind, "length")) len -= 1;
  c->samples++;
  if (live && in_fault(&o->drop, k)) { event(c, "drop: sample %ld", k); return; }
  int copies = live && in_fault(&o->duplicate, k) ? 2 : 1;
  if (live && o->reorder.on && k == o->reorder.step) {
    memcpy(c->reorder_buf, dg, len);
    c->reorder_len = len;
    return;
  }
  int64_t due = now_ns() + (live && in_fault(&o->delay, k) ? o->delay.micros * 1000LL : 0);
  for (int i = 0; i < copies; ++i) {
    if (due > now_ns()) enqueue(c, dg, len, due);
    else send_now(c, dg, len);
  }
  if (c->reorder_len && k == o->reorder.step + 1) {
    send_now(c, c->reorder_buf, c->reorder_len);
    c->reorder_len = 0;
  }
}

/* Apply an acceleration command over one sample: own limits, commanded state, trips. */
static unsigned apply(Controller *c, double u) {
  Options *o = c->o;
  unsigned status = ST_ENABLED;
  if (!isfinite(u)) u = 0.0;
  if (u > o->accel_limit) { u = o->accel_limit; status |= ST_LIMITED; }
  if (u < -o->accel_limit) { u = -o->accel_limit; status |= ST_LIMITED; }
  if (status & ST_LIMITED) c->limited++;
  double dt = 1.0 / o->rate;
  c->xc += c->vc * dt + 0.5 * u * dt * dt;
  c->vc += u * dt;
  c->ac = u;
  plant_step(&c->plant, u);
  if (!c->tripped && (fabs(c->plant.x_table) > o->stroke || fabs(c->plant.v_table) > o->velocity_limit)) {
    c->tripped = 1;
    c->trips++;
  }
  return status;
}

static void start_ramp(Controller *c, const char *why) {
  Options *o = c->o;
  double dt = 1.0 / o->rate;
  c->state = RAMP;
  c->ramp_j = 0;
  c->ramp_n = (long)(o->ramp_time * o->rate + 0.5);
  if (c->ramp_n < 2) c->ramp_n = 2;
  c->ramp_cmd_n = (long)(0.6 * c->ramp_n);
  if (c->ramp_cmd_n < 1) c->ramp_cmd_n = 1;
  /* minimum-jerk stop with free end position: v(T) = a(T) = 0 (quartic displacement) */
  double T = c->ramp_cmd_n * dt;
  c->ramp_v0 = c->vc;
  c->ramp_a0 = c->ac;
  c->ramp_c4 = (c->ramp_v0 + 0.5 * c->ramp_a0 * T) / (2.0 * T * T * T);
  c->ramp_c3 = -(2.0 * c->ramp_a0 / 3.0 + c->ramp_v0 / T) / T;
  event(c, "ramp-down from sample %ld (%g m/s)", c->step, c->vc);
  (void)why;
}

static double ramp_velocity(const Controller *c, double t) {
  return c->ramp_v0 + c->ramp_a0 * t + 3.0 * c->ramp_c3 * t * t + 4.0 * c->ramp_c4 * t * t * t;
}

/* One ramp sample; returns 1 when the ramp is over. */
static int ramp_sample(Controller *c) {
  double dt = 1.0 / c->o->rate;
  double u = 0.0;
  if (c->ramp_j < c->ramp_cmd_n)
    u = (ramp_velocity(c, (c->ramp_j + 1) * dt) - ramp_velocity(c, c->ramp_j * dt)) / dt;
  unsigned status = apply(c, u) | ST_RAMPING | (c->tripped ? ST_TRIPPED : 0);
  status &= ~ST_ENABLED;
  emit_sample(c, c->step, c->cmd_applied_step, status);
  c->step++;
  c->ramp_j++;
  if (c->ramp_j >= c->ramp_n) {
    event(c, "at rest after sample %ld (v = %g m/s)", c->step - 1, c->plant.v_table);
    c->state = IDLE;
    return 1;
  }
  return 0;
}

/* Read one command datagram (already received); 1 if valid. */
static int decode_command(Controller *c, const uint8_t *dg, int len, long *step, double kin[3], unsigned *status) {
  const Layout *l = &c->o->cmd;
  if (len != l->size) return 0;
  int have_step = 0;
  kin[0] = kin[1] = kin[2] = NAN;
  *status = 0;
  for (int i = 0; i < l->n; ++i) {
    const Field *f = &l->f[i];
    switch (f->kind) {
      case K_MAGIC: case K_VERSION: if (get_word(dg, f) != f->value) return 0; break;
      case K_STATUS: *status = (unsigned)get_word(dg, f); break;
      case K_STEP: {
        uint64_t w = get_word(dg, f);
        int bits = 8 * TYPE_SIZE[f->type];
        /* unwrap a narrow counter against the newest step seen */
        long base = c->last_cmd_step < 0 ? 0 : c->last_cmd_step;
        uint64_t mod = bits >= 64 ? 0 : (1ULL << bits);
        long s = (long)w;
        if (mod) {
          long diff = (long)((w - (uint64_t)base) % mod);
          if (diff >= (long)(mod / 2)) diff -= (long)mod;
          s = base + diff;
        }
        *step = s;
        have_step = 1;
        break;
      }
      case K_ACCELERATION: kin[0] = f->gain * get_value(dg, f) + f->offset; break;
      case K_VELOCITY: kin[1] = f->gain * get_value(dg, f) + f->offset; break;
      case K_DISPLACEMENT: kin[2] = f->gain * get_value(dg, f) + f->offset; break;
      default: break;
    }
  }
  return have_step;
}

static void begin_run(Controller *c) {
  plant_reset(&c->plant);
  c->state = RUN;
  c->step = 0;
  c->xc = c->vc = c->ac = 0.0;
  c->tripped = 0;
  c->cmd_applied_step = -1;
  event(c, "start: command 0");
}

static void on_command(Controller *c, long s, const double kin[3], unsigned status) {
  double dt = 1.0 / c->o->rate;
  if (c->state == RAMP || c->stopped) return; /* a controller that took over ignores the link */
  if (c->state == IDLE) {
    if (s != 0) return; /* a test starts at step 0 */
    c->last_cmd_step = -1;
    begin_run(c);
  }
  if (s <= c->last_cmd_step) { c->duplicate_commands++; return; }
  c->commands++;
  c->last_cmd_step = s;
  c->last_cmd_ns = now_ns();
  double u = isfinite(kin[0]) ? kin[0] : 0.0;
  if (!isfinite(kin[0]) && isfinite(kin[2])) u = 0.0; /* a displacement-only layout: this plant takes accelerations */
  c->cmd_acc = u;
  if (isfinite(kin[2])) {
    /* the target must be the double integral of the accelerations, held over each sample */
    double x_next = c->xc + c->vc * dt + 0.5 * u * dt * dt;
    double e = fabs(kin[2] - x_next);
    if (e > c->max_target_error) c->max_target_error = e;
  }
  if (!c->o->controller_clock) {
    if (s != c->step) c->late_commands++;
    long k = s; /* rtdsst clock: sample s computed now with command s */
    c->step = k;
    unsigned st = apply(c, u) | (c->tripped ? ST_TRIPPED : 0);
    c->cmd_applied_step = s;
    emit_sample(c, k, s, st);
    c->step = k + 1;
  }
  if (status & CMD_FINAL) start_ramp(c, "final");
  else if (c->tripped && c->state == RUN) start_ramp(c, "tripped");
}

/* One datagram from the link: a command is handled (its sender becomes the peer), anything else counted.
 * Returns whether it was a command. */
static int take_datagram(Controller *c, const uint8_t *buf, ssize_t n, const struct sockaddr_in *from) {
  if (n < 0 || c->stopped) return 0;
  long s = 0;
  double kin[3];
  unsigned status;
  if (!decode_command(c, buf, (int)n, &s, kin, &status)) {
    c->bad_commands++;
    return 0;
  }
  c->peer = *from; /* samples go to where the commands come from */
  c->have_peer = 1;
  on_command(c, s, kin, status);
  return 1;
}

/* After a stop request: the commands already queued at the socket reached the controller, so each is
 * handled as any other (counted; in rtdsst's clock applied and answered) before the summary line. */
static void drain(Controller *c, uint8_t *buf, size_t size) {
  for (;;) {
    struct sockaddr_in from;
    socklen_t fl = sizeof from;
    ssize_t n = recvfrom(c->sock, buf, size, MSG_DONTWAIT, (struct sockaddr *)&from, &fl);
    if (n < 0) return;
    take_datagram(c, buf, n, &from);
  }
}

static int run(Controller *c) {
  Options *o = c->o;
  int64_t end = now_ns() + (int64_t)(o->max_seconds * 1e9);
  int64_t next_tick = 0, t0 = 0;
  uint8_t buf[2048];
  while (!g_quit) {
    int64_t now = now_ns();
    if (now >= end) break;
    flush_queue(c, now);
    /* when to wake: a due datagram, the watchdog, the next tick, the end */
    int64_t wake = end;
    for (int i = 0; i < c->nqueue; ++i) if (c->queue[i].due < wake) wake = c->queue[i].due;
    if (c->state == RUN) {
      int64_t wd = c->last_cmd_ns + o->watchdog * c->period_ns;
      if (wd < wake) wake = wd;
    }
    if ((c->state == RAMP || (c->state == RUN && o->controller_clock)) && next_tick < wake) wake = next_tick;
    /* ticks on absolute deadlines: sleep until the tick unless a command can come first */
    fd_set fds;
    FD_ZERO(&fds);
    FD_SET(c->sock, &fds);
    int64_t left = wake - now;
    if (left < 0) left = 0;
    struct timeval tv = {(time_t)(left / 1000000000LL), (long)((left % 1000000000LL) / 1000)};
    int ready = select(c->sock + 1, &fds, NULL, NULL, &tv);
    if (ready > 0) {
      struct sockaddr_in from;
      socklen_t fl = sizeof from;
      ssize_t n = recvfrom(c->sock, buf, sizeof buf, 0, (struct sockaddr *)&from, &fl);
      int was_idle = c->state == IDLE;
      if (take_datagram(c, buf, n, &from)) {
        if (was_idle && c->state == RUN && o->controller_clock) {
          t0 = now_ns();
          next_tick = t0 + c->period_ns;
        }
        if (c->state == RAMP && c->ramp_j == 0 && (was_idle || next_tick <= now)) next_tick = now_ns() + c->period_ns;
      }
      continue;
    }
    now = now_ns();
    if (c->state == RUN && now >= c->last_cmd_ns + o->watchdog * c->period_ns) {
      c->watchdog_ramps++;
      event(c, "watchdog: no command for %ld periods", o->watchdog);
      start_ramp(c, "watchdog");
      next_tick = now + c->period_ns;
      continue;
    }
    if ((c->state == RAMP || (c->state == RUN && o->controller_clock)) && now >= next_tick - 20000) {
      if (now < next_tick) sleep_until(next_tick); /* the last few microseconds: absolute sleep */
      if (c->state == RAMP) {
        ramp_sample(c);
      } else {
        /* controller clock: sample `step` with the newest command of step <= step */
        unsigned held = c->last_cmd_step < c->step ? ST_HELD : 0;
        if (held) c->late_commands++;
        double u = c->last_cmd_step >= 0 ? c->cmd_acc : 0.0;
        unsigned st = apply(c, u) | held | (c->tripped ? ST_TRIPPED : 0);
        c->cmd_applied_step = c->last_cmd_step;
        emit_sample(c, c->step, c->last_cmd_step, st);
        c->step++;
        if (c->tripped) start_ramp(c, "tripped");
      }
      next_tick += c->period_ns; /* absolute grid: no drift */
    }
  }
  if (g_quit) drain(c, buf, sizeof buf);
  printf("summary steps=%ld commands=%ld bad_commands=%ld duplicate_commands=%ld late_commands=%ld sent=%ld "
         "watchdog_ramps=%ld limited=%ld trips=%ld max_target_error=%.17g\n",
         c->samples, c->commands, c->bad_commands, c->duplicate_commands, c->late_commands, c->sent,
         c->watchdog_ramps, c->limited, c->trips, c->max_target_error);
  fflush(stdout);
  return 0;
}

int main(int argc, char **argv) {
  static Options o;
  static Controller c;
  parse_options(argc, argv, &o);
  memset(&c, 0, sizeof c);
  c.o = &o;
  c.period_ns = (int64_t)(1e9 / o.rate + 0.5);
  c.last_cmd_step = -1;
  c.rng = o.seed;
  if (plant_init(&c.plant, o.num, o.nnum, o.den, o.nden, o.mass, o.stiff, o.damp, o.nkmat ? o.kmat : NULL,
                 o.nkmat ? o.cmat : NULL, o.nmass, 1.0 / o.rate))
    die("model: G(s) must be proper with a non-zero leading coefficient, masses and stiffnesses > 0");
  c.sock = socket(AF_INET, SOCK_DGRAM, 0);
  if (c.sock < 0) die("cannot open a UDP socket");
  struct sockaddr_in addr;
  memset(&addr, 0, sizeof addr);
  addr.sin_family = AF_INET;
  addr.sin_port = htons((uint16_t)o.port);
  if (inet_pton(AF_INET, o.bind, &addr.sin_addr) != 1) die("--bind: not an IPv4 address");
  if (bind(c.sock, (struct sockaddr *)&addr, sizeof addr) < 0) {
    fprintf(stderr, "reference_controller: cannot bind %s:%d (%s)\n", o.bind, o.port, strerror(errno));
    return 2;
  }
  struct sigaction sa;
  memset(&sa, 0, sizeof sa);
  sa.sa_handler = on_signal;
  sigaction(SIGTERM, &sa, NULL);
  sigaction(SIGINT, &sa, NULL);
  if (o.cpu >= 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(o.cpu, &set);
    if (sched_setaffinity(0, sizeof set, &set) != 0)
      fprintf(stderr, "reference_controller: warning: cannot run on core %d (%s)\n", o.cpu, strerror(errno));
  }
  if (o.priority > 0) {
    struct sched_param sp = {.sched_priority = o.priority};
    if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0)
      fprintf(stderr, "reference_controller: warning: no SCHED_FIFO %d (%s): running at the normal policy\n",
              o.priority, strerror(errno));
  }
  socklen_t alen = sizeof addr;
  getsockname(c.sock, (struct sockaddr *)&addr, &alen); /* the port chosen for --port 0 */
  o.port = ntohs(addr.sin_port);
  printf("ready %s:%d rate=%g clock=%s command=%d bytes sensors=%d bytes\n", o.bind, o.port, o.rate,
         o.controller_clock ? "controller" : "rtdsst", o.cmd.size, o.sen.size);
  fflush(stdout);
  return run(&c);
}
