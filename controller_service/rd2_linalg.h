/* Small dense linear algebra and quaternions of the compiled RD2 law, included by its files
 * (rd2_internal.h): row-major products, LU and Cholesky solves, the largest eigenvalue of a
 * symmetric matrix, and the quaternion product, conjugate, rotation matrix and ZYX Euler angles.
 * Static inline, as they were in the single file: each file's hot loops inline them. */
#ifndef MRS_RD2_LINALG_H
#define MRS_RD2_LINALG_H

#include <math.h>
#include <string.h>

/* ------------------------------------------------------------------ small dense linear algebra */
static inline void matmul(int n, int m, int p, const double *A, const double *B, double *C)
{   /* C (n x p) = A (n x m) B (m x p) */
    for (int i = 0; i < n; i++)
        for (int j = 0; j < p; j++) {
            double s = 0.0;
            for (int k = 0; k < m; k++) s += A[i * m + k] * B[k * p + j];
            C[i * p + j] = s;
        }
}

static inline void matvec(int n, int m, const double *A, const double *x, double *y)
{
    for (int i = 0; i < n; i++) {
        double s = 0.0;
        for (int k = 0; k < m; k++) s += A[i * m + k] * x[k];
        y[i] = s;
    }
}

static inline void matTvec(int n, int m, const double *A, const double *x, double *y)
{   /* y (m) = A^T x, A n x m */
    for (int j = 0; j < m; j++) {
        double s = 0.0;
        for (int i = 0; i < n; i++) s += A[i * m + j] * x[i];
        y[j] = s;
    }
}

/* LU with partial pivoting; solves A X = B in place (A n x n destroyed, B n x nrhs overwritten). */
static inline int lu_solve(int n, double *A, int nrhs, double *B)
{
    for (int c = 0; c < n; c++) {
        int p = c;
        double best = fabs(A[c * n + c]);
        for (int r = c + 1; r < n; r++)
            if (fabs(A[r * n + c]) > best) { best = fabs(A[r * n + c]); p = r; }
        if (best == 0.0 || !isfinite(best)) return ERR_SINGULAR;
        if (p != c) {
            for (int j = 0; j < n; j++) { double t = A[c * n + j]; A[c * n + j] = A[p * n + j]; A[p * n + j] = t; }
            for (int j = 0; j < nrhs; j++) { double t = B[c * nrhs + j]; B[c * nrhs + j] = B[p * nrhs + j]; B[p * nrhs + j] = t; }
        }
        double d = A[c * n + c];
        for (int r = c + 1; r < n; r++) {
            double f = A[r * n + c] / d;
            if (f == 0.0) continue;
            for (int j = c + 1; j < n; j++) A[r * n + j] -= f * A[c * n + j];
            for (int j = 0; j < nrhs; j++) B[r * nrhs + j] -= f * B[c * nrhs + j];
        }
    }
    for (int c = n - 1; c >= 0; c--)
        for (int j = 0; j < nrhs; j++) {
            double s = B[c * nrhs + j];
            for (int k = c + 1; k < n; k++) s -= A[c * n + k] * B[k * nrhs + j];
            B[c * nrhs + j] = s / A[c * n + c];
        }
    return 0;
}

static inline int inverse(int n, const double *A, double *Ainv)
{
    double T[NQ * NQ];
    memcpy(T, A, sizeof(double) * n * n);
    for (int i = 0; i < n * n; i++) Ainv[i] = 0.0;
    for (int i = 0; i < n; i++) Ainv[i * n + i] = 1.0;
    return lu_solve(n, T, n, Ainv);
}

/* The lower Cholesky factor C (n x n, row major, upper part zero) of a symmetric positive definite
 * A (LAPACK dpotrf, lower): ERR_NOT_PD when a pivot is not positive. */
static inline int chol_lower(int n, const double *A, double *C)
{
    memset(C, 0, sizeof(double) * n * n);
    for (int j = 0; j < n; j++) {
        double s = A[j * n + j];
        for (int k = 0; k < j; k++) s -= C[j * n + k] * C[j * n + k];
        if (!(s > 0.0)) return ERR_NOT_PD;
        double d = sqrt(s);
        C[j * n + j] = d;
        for (int i = j + 1; i < n; i++) {
            double v = A[i * n + j];
            for (int k = 0; k < j; k++) v -= C[i * n + k] * C[j * n + k];
            C[i * n + j] = v / d;
        }
    }
    return 0;
}

/* Inverse of a symmetric positive definite matrix through its Cholesky factor (LAPACK's
 * dpotrf/dpotri in the Python law). Returns ERR_NOT_PD when a pivot is not positive. */
static inline int inv_spd(int n, const double *A, double *Ainv)
{
    double L[NQ * NQ], Li[NQ * NQ];
    if (chol_lower(n, A, L)) return ERR_NOT_PD;
    /* Li = L^-1 (lower triangular) */
    memset(Li, 0, sizeof Li);
    for (int j = 0; j < n; j++) {
        Li[j * n + j] = 1.0 / L[j * n + j];
        for (int i = j + 1; i < n; i++) {
            double s = 0.0;
            for (int k = j; k < i; k++) s -= L[i * n + k] * Li[k * n + j];
            Li[i * n + j] = s / L[i * n + i];
        }
    }
    /* A^-1 = Li^T Li */
    for (int i = 0; i < n; i++)
        for (int j = 0; j <= i; j++) {
            double s = 0.0;
            for (int k = i; k < n; k++) s += Li[k * n + i] * Li[k * n + j];
            Ainv[i * n + j] = Ainv[j * n + i] = s;
        }
    return 0;
}

/* Largest eigenvalue of a symmetric matrix (cyclic Jacobi, to machine precision). */
static inline double sym_max_eig(int n, const double *S)
{
    double A[NMAX * NMAX];
    memcpy(A, S, sizeof(double) * n * n);
    for (int sweep = 0; sweep < 60; sweep++) {
        double off = 0.0, diag = 0.0;
        for (int i = 0; i < n; i++) {
            diag += A[i * n + i] * A[i * n + i];
            for (int j = i + 1; j < n; j++) off += A[i * n + j] * A[i * n + j];
        }
        if (off <= 1e-30 * diag || off == 0.0) break;
        for (int p = 0; p < n; p++)
            for (int q = p + 1; q < n; q++) {
                double apq = A[p * n + q];
                if (apq == 0.0) continue;
                double theta = (A[q * n + q] - A[p * n + p]) / (2.0 * apq);
                double t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
                for (int k = 0; k < n; k++) {   /* columns p, q */
                    double akp = A[k * n + p], akq = A[k * n + q];
                    A[k * n + p] = c * akp - s * akq;
                    A[k * n + q] = s * akp + c * akq;
                }
                for (int k = 0; k < n; k++) {   /* rows p, q */
                    double apk = A[p * n + k], aqk = A[q * n + k];
                    A[p * n + k] = c * apk - s * aqk;
                    A[q * n + k] = s * apk + c * aqk;
                }
            }
    }
    double m = A[0];
    for (int i = 1; i < n; i++) if (A[i * n + i] > m) m = A[i * n + i];
    return m;
}

/* ------------------------------------------------------------------ quaternions (dynamics/quaternion.py) */
static inline void qmul(const double *a, const double *b, double *o)
{
    double r[4];
    r[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
    r[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
    r[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
    r[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
    memcpy(o, r, sizeof r);
}

static inline void qconj(const double *q, double *o) { o[0] = q[0]; o[1] = -q[1]; o[2] = -q[2]; o[3] = -q[3]; }

static inline void to_matrix(const double *q, double *R)
{
    double w = q[0], x = q[1], y = q[2], z = q[3];
    R[0] = 1 - 2 * (y * y + z * z); R[1] = 2 * (x * y - w * z);     R[2] = 2 * (x * z + w * y);
    R[3] = 2 * (x * y + w * z);     R[4] = 1 - 2 * (x * x + z * z); R[5] = 2 * (y * z - w * x);
    R[6] = 2 * (x * z - w * y);     R[7] = 2 * (y * z + w * x);     R[8] = 1 - 2 * (x * x + y * y);
}

static inline void from_euler_zyx(double roll, double pitch, double yaw, double *q)
{
    double cr = cos(0.5 * roll), sr = sin(0.5 * roll);
    double cp = cos(0.5 * pitch), sp = sin(0.5 * pitch);
    double cy = cos(0.5 * yaw), sy = sin(0.5 * yaw);
    q[0] = cr * cp * cy + sr * sp * sy;
    q[1] = sr * cp * cy - cr * sp * sy;
    q[2] = cr * sp * cy + sr * cp * sy;
    q[3] = cr * cp * sy - sr * sp * cy;
}

#endif
