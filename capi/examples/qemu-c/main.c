/* perch's C example firmware for QEMU's mps2-an386 (Cortex-M4F): the Rust firmware
   (deploy/firmware) in C, through perch-capi.

   It initialises a controller from the blob in flash (data.S; a float blob with
   perch_init, an int8 one with perch_init_int8 when PERCH_TABLES_BYTES is set), runs one tick per
   embedded observation row, and prints what deploy/firmware prints, so that the host
   can compare the two bit for bit:
   - per tick: the action entries as 8-digit hex f32 bits, then the fault code (ok,
     read, nonfinite<i>, range<i>, action<i>);
   - lines starting with '#' are information: the actor's shape, the statistics, and
     "# ram static S stack P" (static RAM and the stack's high-water mark in bytes, from
     the paint startup.c puts on the stack).
   The clock is SysTick (the 25 MHz core clock on this board), extended to 64 bits by
   counting wraps between readings. Ticks run back to back, so the schedule is
   re-anchored before each (perch_restart), as the Rust firmware does. Exit status 0 on
   success, 1 on any error. Built by build.sh. */
#include <stddef.h>
#include <stdint.h>

#include "perch.h"
#include "semihost.h"

extern const uint8_t perch_blob[], perch_blob_end[];
extern const uint8_t perch_obs[], perch_obs_end[];
extern uint32_t _sdata, _ebss, _estack;
extern const uint32_t stack_paint;

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_RELOAD 0x00ffffffu

/* The core clock of this board (QEMU's model), SysTick's rate. */
#define CORE_HZ 25000000ull

struct systick {
  uint32_t last;
  uint64_t wraps;
};

static uint64_t systick_now(void *ctx) {
  struct systick *c = ctx;
  uint32_t v = SYST_CVR;
  if (v > c->last) c->wraps++; /* the down-counter reloaded since the last reading */
  c->last = v;
  return c->wraps * (SYST_RELOAD + 1ull) + (SYST_RELOAD - v);
}

static PerchController ctrl;
static struct systick clk = {SYST_RELOAD, 0};

/* PERCH_TABLES_BYTES (build.sh): 0 for a float blob (perch_init), else the bytes of the
   buffer an int8 blob's tables go to (perch_init_int8; at least perch_int8_tables_len). */
#ifndef PERCH_TABLES_BYTES
#define PERCH_TABLES_BYTES 0
#endif
#if PERCH_TABLES_BYTES > 0
static uint32_t tables[(PERCH_TABLES_BYTES + 3) / 4];
#endif

/* A line being built: text appended, then written out. */
struct line {
  char buf[256];
  size_t len;
};

static void put(struct line *l, const char *s) {
  while (*s && l->len + 1 < sizeof l->buf) l->buf[l->len++] = *s++;
  l->buf[l->len] = 0;
}

static void put_u64(struct line *l, uint64_t v) {
  char tmp[21];
  int i = 20;
  tmp[i] = 0;
  do {
    tmp[--i] = (char)('0' + v % 10);
    v /= 10;
  } while (v);
  put(l, tmp + i);
}

static void put_hex32(struct line *l, uint32_t v) {
  char tmp[9];
  for (int i = 7; i >= 0; i--, v >>= 4) tmp[i] = "0123456789abcdef"[v & 15];
  tmp[8] = 0;
  put(l, tmp);
}

static void flush(struct line *l) {
  put(l, "\n");
  semihost_write(l->buf);
  l->len = 0;
  l->buf[0] = 0;
}

static uint32_t bits(float f) {
  union {
    float f;
    uint32_t u;
  } c = {f};
  return c.u;
}

static int fail(const char *what, PerchStatus s) {
  struct line l = {{0}, 0};
  put(&l, "# ");
  put(&l, what);
  put(&l, " failed with status -");
  put_u64(&l, (uint64_t)(-(int64_t)s));
  flush(&l);
  return 1;
}

int main(void) {
  struct line l = {{0}, 0};
  SYST_RVR = SYST_RELOAD;
  SYST_CVR = 0;
  SYST_CSR = 0x5; /* core clock, no interrupt, enabled */

  size_t blob_len = (size_t)(perch_blob_end - perch_blob);
#if PERCH_TABLES_BYTES > 0
  /* An int8 blob: its derived constants go to a buffer of ours. */
  size_t need = 0;
  PerchStatus s = perch_int8_tables_len(perch_blob, blob_len, &need);
  if (s != PERCH_STATUS_OK) return fail("perch_int8_tables_len", s);
  if (need > sizeof tables) return fail("tables size", PERCH_STATUS_ERR_TABLES_LENGTH);
  s = perch_init_int8(&ctrl, perch_blob, blob_len, CORE_HZ, systick_now, &clk, tables,
                      sizeof tables);
  if (s != PERCH_STATUS_OK) return fail("perch_init_int8", s);
#else
  PerchStatus s = perch_init(&ctrl, perch_blob, blob_len, CORE_HZ, systick_now, &clk);
  if (s != PERCH_STATUS_OK) return fail("perch_init", s);
#endif
  PerchDims d;
  s = perch_dims(&ctrl, &d);
  if (s != PERCH_STATUS_OK) return fail("perch_dims", s);
  size_t row_bytes = 4u * d.obs;
  size_t rows = (size_t)(perch_obs_end - perch_obs) / row_bytes;
  put(&l, "# actor ");
  put_u64(&l, d.obs);
  put(&l, "-");
  put_u64(&l, d.h1);
  put(&l, "-");
  put_u64(&l, d.h2);
  put(&l, "-");
  put_u64(&l, d.act);
  put(&l, " through perch-capi (");
  put_u64(&l, (uint64_t)(perch_blob_end - perch_blob));
  put(&l, " blob bytes, ");
  put_u64(&l, rows);
  put(&l, " observation rows)");
  flush(&l);

  float action[8];
  if (d.act > 8) return fail("action size", PERCH_STATUS_ERR_LENGTH);
  for (size_t r = 0; r < rows; r++) {
    const float *obs = (const float *)(const void *)(perch_obs + r * row_bytes);
    s = perch_restart(&ctrl);
    if (s != PERCH_STATUS_OK) return fail("perch_restart", s);
    s = perch_tick(&ctrl, obs, d.obs, action, d.act);
    if (s != PERCH_STATUS_OK && s != PERCH_STATUS_FAULT) return fail("perch_tick", s);
    PerchGuard g;
    s = perch_guard(&ctrl, &g);
    if (s != PERCH_STATUS_OK) return fail("perch_guard", s);
    for (uint32_t i = 0; i < d.act; i++) {
      if (i) put(&l, " ");
      put_hex32(&l, bits(action[i]));
    }
    static const char *const codes[] = {"ok", "read", "nonfinite", "range", "action"};
    put(&l, " ");
    put(&l, codes[g.fault]);
    if (g.fault >= PERCH_FAULT_KIND_NON_FINITE) put_u64(&l, g.index);
    flush(&l);
  }

  PerchStats st;
  s = perch_stats(&ctrl, &st);
  if (s != PERCH_STATUS_OK) return fail("perch_stats", s);
  put(&l, "# stats ticks ");
  put_u64(&l, st.ticks);
  put(&l, " faults ");
  put_u64(&l, st.faults);
  put(&l, " nonfinite ");
  put_u64(&l, st.nonfinite);
  put(&l, " range ");
  put_u64(&l, st.out_of_range);
  put(&l, " late ");
  put_u64(&l, st.late);
  put(&l, " overruns ");
  put_u64(&l, st.overruns);
  put(&l, " compute_cycles min ");
  put_u64(&l, st.compute_min);
  put(&l, " mean ");
  put_u64(&l, st.ticks ? st.compute_sum / st.ticks : 0);
  put(&l, " max ");
  put_u64(&l, st.compute_max);
  flush(&l);

  const uint32_t *p = &_ebss;
  while (p < &_estack && *p == stack_paint) p++;
  put(&l, "# ram static ");
  put_u64(&l, (uint64_t)((uintptr_t)&_ebss - (uintptr_t)&_sdata));
  put(&l, " stack ");
  put_u64(&l, (uint64_t)((uintptr_t)&_estack - (uintptr_t)p));
  flush(&l);
  return 0;
}
