/* The elementwise half of a tick of `tick_kernel.WindowKernel`, fused into one pass.
 *
 * Why: after the tick's matmul, the forward runs a leak (U += a ⊙ U_prev) and a logistic
 * (P = σ(U)); the backward a logistic derivative and a leak (δ = g ⊙ P(1 − P) + a ⊙ δ_next).
 * As torch calls that is two passes over the (D, B) block each, and torch's CPU logistic
 * costs about 1 ns an element on the AMD EPYC (Zen 3) machine: a quarter of a forward tick.
 * Here each is one pass with an exp that the compiler vectorises (no libm call in the loop).
 *
 * Layout: row-major (D, B) blocks, float32, contiguous; keep (D,) = 1 − 1/τ per row.
 * Compiled by `native_kernel.py` with the machine's C compiler and loaded with ctypes.
 */
#include <stdint.h>

/* e^x for x in about [−87, 88], relative error about 2e-7 (a few float ulp): x = n ln 2 + r
 * with |r| ≤ ln 2 / 2, e^r by its degree-6 Taylor polynomial, 2^n written into the exponent.
 * Branch-free and call-free so that gcc -O3 vectorises the loops that use it; the rounding
 * trick needs IEEE arithmetic, so never build this with -ffast-math. */
static inline float exp_approx(float x) {
    const float log2e = 1.44269504088896341f;
    const float ln2_hi = 0.693359375f, ln2_lo = -2.12194440e-4f;
    x = x < -87.0f ? -87.0f : (x > 88.0f ? 88.0f : x);
    const float shifter = 12582912.0f; /* 1.5 · 2^23: adding it rounds to an integer */
    float n = (x * log2e + shifter) - shifter;
    float r = (x - n * ln2_hi) - n * ln2_lo;
    float p = 1.0f + r * (1.0f + r * (0.5f + r * (1.0f / 6.0f + r * (1.0f / 24.0f
              + r * (1.0f / 120.0f + r * (1.0f / 720.0f))))));
    union { float f; int32_t i; } scale;
    scale.i = ((int32_t)n + 127) << 23;
    return p * scale.f;
}

static inline float logistic(float u) { return 1.0f / (1.0f + exp_approx(-u)); }

/* Forward: U[d, b] += keep[d] · U_prev[d, b];  P[d, b] = σ(U[d, b]). */
void leak_logistic(float *restrict u, const float *restrict u_prev,
                   const float *restrict keep, float *restrict p, int64_t rows, int64_t cols) {
    for (int64_t d = 0; d < rows; ++d) {
        const float a = keep[d];
        float *ud = u + d * cols;
        const float *upd = u_prev + d * cols;
        float *pd = p + d * cols;
        for (int64_t b = 0; b < cols; ++b) {
            const float v = ud[b] + a * upd[b];
            ud[b] = v;
            pd[b] = logistic(v);
        }
    }
}

/* Backward: δ[d, b] = g[d, b] · P[d, b] (1 − P[d, b]) + keep[d] · δ_next[d, b]. */
void logistic_leak_grad(float *restrict delta, const float *restrict g,
                        const float *restrict p, const float *restrict keep,
                        const float *restrict delta_next, int64_t rows, int64_t cols) {
    for (int64_t d = 0; d < rows; ++d) {
        const float a = keep[d];
        const int64_t o = d * cols;
        for (int64_t b = 0; b < cols; ++b) {
            const float s = p[o + b];
            delta[o + b] = g[o + b] * s * (1.0f - s) + a * delta_next[o + b];
        }
    }
}
