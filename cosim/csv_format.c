/* Rows of doubles as CSV text, each value written exactly as Python's printf-style operator writes
 * it (`fmt % x`, which np.savetxt uses): "%.17g" (17 significant digits), "%d" (int(x), truncated
 * toward zero) or "%.3f". glibc's printf and Python's float formatting (David Gay's dtoa) both
 * round the exact binary value correctly (ties to even), so the digits agree; the spellings of the
 * non-finite values are Python's ("nan" whatever the sign bit, "inf", "-inf").
 * tests/test_csv_format.py compares the two on random bit patterns of every exponent. */
#include <math.h>
#include <stdio.h>
#include <string.h>

enum { FMT_G17 = 0, FMT_INT = 1, FMT_F3 = 2 };

/* Longest text of one value: "-2.2250738585072014e-308" (24) and int64 (20), "%.3f" of < 1e16 (21). */
#define MRS_MAX_VALUE 32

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
    case FMT_G17: return snprintf(p, MRS_MAX_VALUE, "%.17g", x);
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
