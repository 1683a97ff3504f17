/* The tick loops of `tick_kernel.WindowKernel`, forward and backward, in one call each.
 *
 * Why: a window's free energy is a chain of K ticks, each a (rows × D) @ (D × B) product
 * followed by a leak and a logistic (backward: the transposed product, the logistic's
 * derivative and the leak). At the planner's sizes a tick takes about 30 µs, so torch's
 * per-call dispatch and the Python loop around it are a fifth of it; and a fifth of every
 * packed matrix is structural zeros (the blocks between layers that do not talk to each
 * other), which a dense BLAS call multiplies anyway. Here each direction is one call that
 * runs every tick, and each product skips the zero blocks (`gemm_planned`).
 *
 * Layout: every tick's block is row-major (rows, B) float32, B = the batch, contiguous, and
 * tick k's block sits at base + k · stride. keep (D,) = 1 − 1/τ per unit.
 * Compiled by `native_kernel.py` with the machine's C compiler and loaded with ctypes.
 */
#include <stdint.h>
#include <string.h>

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

/* Forward elementwise half: U[d, b] += keep[d] · U_prev[d, b];  P[d, b] = σ(U[d, b]). */
static void leak_logistic(float *restrict u, const float *restrict u_prev,
                          const float *restrict keep, float *restrict p, int64_t rows,
                          int64_t cols) {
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

/* Backward elementwise half: δ[d, b] = g[d, b] · P[d, b] (1 − P[d, b]) + keep[d] · δ_next[d, b]. */
static void logistic_leak_grad(float *restrict delta, const float *restrict g,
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

/* The product of a packed matrix W (M × ldw, row-major) with a tick's block X, skipping
 * W's structural zeros. The plan (built by `tick_kernel._tile_plan`) is a stream of int32:
 * the number of tiles, then per tile: its row count n ≤ TM, TM row indices (unused ones
 * repeat the last), its segment count s, and s pairs [k0, k1) of the columns of W that are
 * not zero in any of its rows. Rows with the same zero pattern share tiles, so a tile's
 * segments skip whole blocks. Each tile is computed TM rows × 16 columns at a time in
 * registers (the 6 × 16 shape of the classic AVX2 micro-kernel: 12 accumulators), then
 * 8, 4 and 1 columns for the batch's remainder. Skipped products are exact zeros, so the
 * sum is the dense one up to the order of additions. */
#define TM 6
typedef float v8 __attribute__((vector_size(32)));
typedef float v8u __attribute__((vector_size(32), aligned(4)));
typedef float v4 __attribute__((vector_size(16)));
typedef float v4u __attribute__((vector_size(16), aligned(4)));
/* a broadcast written out: `(v8){} + s` would add 0.0 (not an identity for −0.0) on
 * every use, a dependent add in each accumulator's chain */
#define SPLAT_v8(s) ((v8){s, s, s, s, s, s, s, s})
#define SPLAT_v4(s) ((v4){s, s, s, s})

#define TILE(NAME, VT, VTU, NV, W)                                                        \
    static inline void NAME(const float *const *wr, int rows, const int32_t *seg, int nseg, \
                            const float *x, int64_t ldx, float *const *yr,               \
                            const float *bias, int64_t c0) {                             \
        VT acc[TM][NV];                                                                  \
        for (int i = 0; i < TM; ++i)                                                     \
            for (int v = 0; v < NV; ++v) acc[i][v] = SPLAT_##VT(bias[i]);                \
        for (int s = 0; s < nseg; ++s)                                                   \
            for (int32_t k = seg[2 * s]; k < seg[2 * s + 1]; ++k) {                      \
                const float *xk = x + k * ldx + c0;                                      \
                VT xv[NV];                                                               \
                for (int v = 0; v < NV; ++v) xv[v] = *(const VTU *)(xk + v * W);         \
                for (int i = 0; i < TM; ++i) {                                           \
                    const VT w = SPLAT_##VT(wr[i][k]);                                   \
                    for (int v = 0; v < NV; ++v) acc[i][v] += w * xv[v];                 \
                }                                                                        \
            }                                                                            \
        for (int i = 0; i < rows; ++i)                                                   \
            for (int v = 0; v < NV; ++v) *(VTU *)(yr[i] + c0 + v * W) = acc[i][v];       \
    }
TILE(tile16, v8, v8u, 2, 8)
TILE(tile8, v8, v8u, 1, 8)
TILE(tile4, v4, v4u, 1, 4)

/* Y = W X (+ bias per row if bias is not NULL); X (·, n) and Y (M, n) row-major, ld n.
 * Never inlined: inlined into the backward loop, gcc turned the micro-kernel's two loads
 * of X per column step into twelve (one per multiply-add), which ran it at half speed. */
__attribute__((noinline)) static void gemm_planned(const int32_t *plan, const float *w, int64_t ldw, const float *bias,
                         const float *x, float *y, int64_t n) {
    const int32_t tiles = *plan++;
    for (int32_t t = 0; t < tiles; ++t) {
        const int rows = *plan++;
        const float *wr[TM];
        float *yr[TM];
        float b[TM];
        for (int i = 0; i < TM; ++i) {
            wr[i] = w + (int64_t)plan[i] * ldw;
            yr[i] = y + (int64_t)plan[i] * n;
            b[i] = bias ? bias[plan[i]] : 0.0f;
        }
        plan += TM;
        const int nseg = *plan++;
        const int32_t *seg = plan;
        plan += 2 * nseg;
        int64_t c = 0;
        for (; c + 16 <= n; c += 16) tile16(wr, rows, seg, nseg, x, n, yr, b, c);
        if (c + 8 <= n) { tile8(wr, rows, seg, nseg, x, n, yr, b, c); c += 8; }
        if (c + 4 <= n) { tile4(wr, rows, seg, nseg, x, n, yr, b, c); c += 4; }
        for (; c < n; ++c)
            for (int i = 0; i < rows; ++i) {
                float a = b[i];
                for (int s = 0; s < nseg; ++s)
                    for (int32_t k = seg[2 * s]; k < seg[2 * s + 1]; ++k)
                        a += wr[i][k] * x[k * n + c];
                yr[i][c] = a;
            }
    }
}

/* All K ticks forward, then the read-out tick K. Tick k: outputs[k + 1] = W inputs[k] + bias
 * (W over the first `in_rows` rows of the input: [P_k; z_k]); U_{k+1} (its first D rows)
 * += keep ⊙ U_k; P_{k+1} (the first D rows of inputs[k + 1]) = σ(U_{k+1}); then the first
 * held[k] rows of U_{k+1} and P_{k+1} are reset to U_0 and P_0 (layers not started yet). */
void window_forward(const int32_t *plan, const float *w, int64_t ldw, const float *bias,
                    const float *keep, float *inputs, int64_t in_stride, float *outputs,
                    int64_t out_stride, const int32_t *held, int64_t d, int64_t ticks,
                    int64_t batch) {
    for (int64_t k = 0; k < ticks; ++k) {
        float *u = outputs + (k + 1) * out_stride, *p = inputs + (k + 1) * in_stride;
        gemm_planned(plan, w, ldw, bias, inputs + k * in_stride, u, batch);
        leak_logistic(u, u - out_stride, keep, p, d, batch);
        if (held[k]) {
            memcpy(u, outputs, (size_t)(held[k] * batch) * sizeof(float));
            memcpy(p, inputs, (size_t)(held[k] * batch) * sizeof(float));
        }
    }
    gemm_planned(plan, w, ldw, bias, inputs + ticks * in_stride,
                 outputs + (ticks + 1) * out_stride, batch);
}

/* All ticks backward, j = K … 0: back[j] = Wb grads[j + 1] ([∂F/∂P_j; ∂F/∂z_j]); for j > 0,
 * δ_j (the first D rows of grads[j]) = ∂F/∂P_j ⊙ P_j (1 − P_j) + keep ⊙ δ_{j+1}, and its
 * first held[j − 1] rows are 0 (held cells are constants). */
void window_backward(const int32_t *plan, const float *wb, int64_t ldwb, const float *keep,
                     float *grads, int64_t g_stride, float *back, int64_t back_stride,
                     const float *inputs, int64_t in_stride, const int32_t *held, int64_t d,
                     int64_t ticks, int64_t batch) {
    for (int64_t j = ticks; j >= 0; --j) {
        float *g = back + j * back_stride;
        gemm_planned(plan, wb, ldwb, NULL, grads + (j + 1) * g_stride, g, batch);
        if (j == 0) break;
        float *delta = grads + j * g_stride;
        logistic_leak_grad(delta, g, inputs + j * in_stride, keep, delta + g_stride, d, batch);
        if (held[j - 1]) memset(delta, 0, (size_t)(held[j - 1] * batch) * sizeof(float));
    }
}
