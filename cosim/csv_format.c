/* Rows of doubles as CSV text, each value written exactly as Python's printf-style operator writes
 * it (`fmt % x`, which np.savetxt uses): "%.17g" (17 significant digits), "%d" (int(x), truncated
 * toward zero) or "%.3f". glibc's printf and Python's float formatting (David Gay's dtoa) both
 * round the exact binary value correctly (ties to even), so the digits agree; the spellings of the
 * non-finite values are Python's ("nan" whatever the sign bit, "inf", "-inf").
 * "%.17g" has a fast path (g17_fast): the 17 digits from a 192-bit product of the significand and a
 * 128-bit truncation of 10^k, rounded to nearest where the truncation error cannot change the
 * rounding, else (near a tie, about one value in 10^20 of random data) glibc's printf. This is the
 * classic "exact when provably so, else bignum" scheme of fast float printing (Steele & White 1990,
 * Loitsch, "Printing floating-point numbers quickly and accurately with integers", PLDI 2010).
 * tests/test_host_native.py compares with Python on random bit patterns of every exponent. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

enum { FMT_G17 = 0, FMT_INT = 1, FMT_F3 = 2 };

/* Longest text of one value: "-2.2250738585072014e-308" (24) and int64 (20), "%.3f" of < 1e16 (21). */
#define MRS_MAX_VALUE 32


/* 10^k ~ P_k 2^(q_k), P_k in [2^127, 2^128) truncated (exact when ``exact``), for k in
 * [POW10_MIN, POW10_MIN + POW10_N); set once by the loader (host_native.py, exact big integers). */
#define POW10_MIN (-350)
#define POW10_N 700
static uint64_t pow10_hi[POW10_N], pow10_lo[POW10_N];
static int pow10_q[POW10_N], pow10_exact[POW10_N], pow10_ready = 0;

void mrs_format_set_pow10(const uint64_t *hi, const uint64_t *lo, const int *q, const int *exact)
{
    for (int i = 0; i < POW10_N; i++) {
        pow10_hi[i] = hi[i]; pow10_lo[i] = lo[i]; pow10_q[i] = q[i]; pow10_exact[i] = exact[i];
    }
    pow10_ready = 1;
}

typedef unsigned __int128 u128;

/* The 17-digit decimal significand N (10^16 <= N < 10^17) and exponent X of |x| = N 10^(X - 16),
 * correctly rounded (ties excluded); 0 when the truncation of 10^k leaves the rounding undecided. */
static int g17_digits(double ax, uint64_t *n_out, int *x_out)
{
    int e2;
    double fr = frexp(ax, &e2);                     /* ax = fr 2^e2, fr in [0.5, 1) */
    uint64_t m = (uint64_t)ldexp(fr, 53);           /* exact: 53 significant bits */
    e2 -= 53;                                       /* ax = m 2^e2, 2^52 <= m < 2^53 */
    int X = (int)floor(log10(ax));
    for (int attempt = 0; attempt < 3; attempt++) {
        int k = 16 - X, i = k - POW10_MIN;
        if (i < 0 || i >= POW10_N) return 0;
        u128 plo = (u128)m * pow10_lo[i], phi = (u128)m * pow10_hi[i];
        uint64_t r0 = (uint64_t)plo;
        u128 mid = (plo >> 64) + (uint64_t)phi;
        uint64_t r1 = (uint64_t)mid;
        uint64_t r2 = (uint64_t)(phi >> 64) + (uint64_t)(mid >> 64);
        u128 top = ((u128)r2 << 64) | r1;           /* M = top 2^64 + r0 = m P_k */
        int sh = -(e2 + pow10_q[i]);                /* y = |x| 10^k = M 2^-sh */
        if (sh < 66 || sh > 190) return 0;
        int s = sh - 64;
        uint64_t n0 = (uint64_t)(top >> s);
        u128 f_hi = top & (((u128)1 << s) - 1), half_hi = (u128)1 << (s - 1);
        if (n0 < 10000000000000000ULL) { X--; continue; }
        if (n0 >= 100000000000000000ULL) { X++; continue; }
        uint64_t n;
        if (pow10_exact[i]) {                       /* M exact: F < half, F > half, or a tie */
            if (f_hi < half_hi) n = n0;
            else if (f_hi > half_hi || r0 != 0) n = n0 + 1;
            else return 0;
        } else {                                    /* true M in [M, M + m): its fraction in [F, F + m) */
            uint64_t r0m = r0 + m;
            u128 f_hi_m = f_hi + (r0m < r0);
            if (f_hi >= half_hi) n = n0 + 1;
            else if (f_hi_m < half_hi) n = n0;
            else return 0;
        }
        if (n == 100000000000000000ULL) { n = 10000000000000000ULL; X++; }
        *n_out = n; *x_out = X;
        return 1;
    }
    return 0;
}

/* "%.17g" of a finite x from its digits (C's and Python's %g: exponent form if X < -4 or X >= 17,
 * trailing zeros and a bare point dropped), or 0 if g17_digits cannot decide. */
static int g17_fast(char *p, double x)
{
    uint64_t n;
    int X;
    char d[17], *q = p;
    if (x == 0.0) {
        if (signbit(x)) *q++ = '-';
        *q++ = '0';
        return (int)(q - p);
    }
    if (!pow10_ready || !g17_digits(fabs(x), &n, &X)) return 0;
    for (int j = 16; j >= 0; j--) { d[j] = (char)('0' + n % 10); n /= 10; }
    int nd = 17;
    while (nd > 1 && d[nd - 1] == '0') nd--;
    if (x < 0) *q++ = '-';
    if (X < -4 || X >= 17) {
        *q++ = d[0];
        if (nd > 1) { *q++ = '.'; memcpy(q, d + 1, nd - 1); q += nd - 1; }
        int ex = X < 0 ? -X : X;
        *q++ = 'e'; *q++ = X < 0 ? '-' : '+';
        if (ex >= 100) *q++ = (char)('0' + ex / 100);
        *q++ = (char)('0' + ex / 10 % 10); *q++ = (char)('0' + ex % 10);
    } else if (X >= 0) {
        memcpy(q, d, X + 1); q += X + 1;
        if (nd > X + 1) { *q++ = '.'; memcpy(q, d + X + 1, nd - X - 1); q += nd - X - 1; }
    } else {
        *q++ = '0'; *q++ = '.';
        for (int j = 0; j < -X - 1; j++) *q++ = '0';
        memcpy(q, d, nd); q += nd;
    }
    return (int)(q - p);
}

static int put_value(char *p, double x, int kind)
{
    if (isnan(x))
        return kind == FMT_INT ? -1 : (memcpy(p, "nan", 3), 3);
    if (isinf(x)) {
        if (kind == FMT_INT) return -1;
        if (x < 0) { memcpy(p, "-inf", 4); return 4; }
        memcpy(p, "inf", 3);
        return 3;
    }
    switch (kind) {
    case FMT_G17: {
        int n = g17_fast(p, x);
        return n > 0 ? n : snprintf(p, MRS_MAX_VALUE, "%.17g", x);
    }
    case FMT_INT:
        if (!(fabs(x) < 9.0e18)) return -1;          /* int(x) beyond int64: the caller formats it */
        return snprintf(p, MRS_MAX_VALUE, "%lld", (long long)x);
    case FMT_F3:
        if (!(fabs(x) < 1.0e16)) return -1;
        return snprintf(p, MRS_MAX_VALUE, "%.3f", x);
    default: return -1;
    }
}

/* Format data (rows x cols, row-major) with kinds[cols] (FMT_*), values separated by ',' and rows
 * ended by '\n', into out (capacity cap >= rows * cols * MRS_MAX_VALUE). Returns the number of
 * bytes written, or -1 - (index of the value) for a value this function does not format (an
 * integer beyond int64, a non-finite value in an integer column, a "%.3f" value >= 1e16). */
long mrs_format_rows(const double *data, long rows, long cols, const int *kinds, char *out, long cap)
{
    char *p = out;
    if (cap < rows * cols * MRS_MAX_VALUE) return -1;
    for (long i = 0; i < rows; i++) {
        const double *row = data + i * cols;
        for (long j = 0; j < cols; j++) {
            int n = put_value(p, row[j], kinds[j]);
            if (n < 0) return -1 - (i * cols + j);
            p += n;
            *p++ = j + 1 < cols ? ',' : '\n';
        }
    }
    return (long)(p - out);
}

int mrs_max_value_chars(void) { return MRS_MAX_VALUE; }
