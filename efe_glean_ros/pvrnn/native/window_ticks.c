/* The tick loops of `tick_kernel.WindowKernel`, forward and backward, in one call each.
 *
 * Why: a window's free energy is a chain of K ticks, each a (rows × D) @ (D × B) product
 * followed by a leak and a logistic (backward: the transposed product, the logistic's
 * derivative and the leak). At the planner's sizes a tick takes about 30 µs, so torch's
 * per-call dispatch and the Python loop around it are a fifth of it; and a fifth of every
 * packed matrix is structural zeros (the blocks between layers that do not talk to each
 * other), which a dense BLAS call multiplies anyway. Here each direction is one call that
 * runs every tick, and each product skips the zero blocks (`gemm_planned`). The latent
 * units' and the read-outs' elementwise work around the loops is here too (end of file),
 * about thirty small torch calls per iteration otherwise.
 *
 * Layout: every tick's block is row-major (rows, B) float32, B = the batch, contiguous, and
 * tick k's block sits at base + k · stride. keep (D,) = 1 − 1/τ per unit.
 * Compiled by `native_kernel.py` with the machine's C compiler and loaded with ctypes.
 */
#include <math.h>
#include <pthread.h>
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

/* Columns [c0, c1) of row-major blocks of row length ld. */
typedef struct { int64_t ld, c0, c1; } Cols;

/* Forward elementwise half: U[d, b] += keep[d] · U_prev[d, b];  P[d, b] = σ(U[d, b]). */
static void leak_logistic(float *restrict u, const float *restrict u_prev,
                          const float *restrict keep, float *restrict p, int64_t rows,
                          Cols c) {
    for (int64_t d = 0; d < rows; ++d) {
        const float a = keep[d];
        float *ud = u + d * c.ld;
        const float *upd = u_prev + d * c.ld;
        float *pd = p + d * c.ld;
        for (int64_t b = c.c0; b < c.c1; ++b) {
            const float v = ud[b] + a * upd[b];
            ud[b] = v;
            pd[b] = logistic(v);
        }
    }
}

/* Backward elementwise half: δ[d, b] = g[d, b] · P[d, b] (1 − P[d, b]) + keep[d] · δ_next[d, b]. */
static void logistic_leak_grad(float *restrict delta, const float *restrict g,
                               const float *restrict p, const float *restrict keep,
                               const float *restrict delta_next, int64_t rows, Cols c) {
    for (int64_t d = 0; d < rows; ++d) {
        const float a = keep[d];
        const int64_t o = d * c.ld;
        for (int64_t b = c.c0; b < c.c1; ++b) {
            const float s = p[o + b];
            delta[o + b] = g[o + b] * s * (1.0f - s) + a * delta_next[o + b];
        }
    }
}

/* The product of a packed matrix W (M × ldw, row-major) with a tick's block X, skipping
 * W's structural zeros. The plan (built by `native_tick_loops._tile_plan`) is a stream of int32:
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

/* Columns c of Y = W X (+ bias per row if bias is not NULL); X and Y row-major, ld c.ld.
 * Never inlined: inlined into the backward loop, gcc turned the micro-kernel's two loads
 * of X per column step into twelve (one per multiply-add), which ran it at half speed. */
__attribute__((noinline))
static void gemm_planned(const int32_t *plan, const float *w, int64_t ldw, const float *bias,
                         const float *x, float *y, Cols cols) {
    const int64_t n = cols.ld;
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
        int64_t c = cols.c0;
        const int64_t end = cols.c1;
        for (; c + 16 <= end; c += 16) tile16(wr, rows, seg, nseg, x, n, yr, b, c);
        if (c + 8 <= end) { tile8(wr, rows, seg, nseg, x, n, yr, b, c); c += 8; }
        if (c + 4 <= end) { tile4(wr, rows, seg, nseg, x, n, yr, b, c); c += 4; }
        for (; c < end; ++c)
            for (int i = 0; i < rows; ++i) {
                float a = b[i];
                for (int s = 0; s < nseg; ++s)
                    for (int32_t k = seg[2 * s]; k < seg[2 * s + 1]; ++k)
                        a += wr[i][k] * x[k * n + c];
                yr[i][c] = a;
            }
    }
}

/* Set the first `rows` rows of dst to those of src, in columns c. */
static void copy_rows(float *dst, const float *src, int64_t rows, Cols c) {
    for (int64_t r = 0; r < rows; ++r)
        memcpy(dst + r * c.ld + c.c0, src + r * c.ld + c.c0,
               (size_t)(c.c1 - c.c0) * sizeof(float));
}

static void zero_rows(float *dst, int64_t rows, Cols c) {
    for (int64_t r = 0; r < rows; ++r)
        memset(dst + r * c.ld + c.c0, 0, (size_t)(c.c1 - c.c0) * sizeof(float));
}

/* One call's arguments: forward (wb == NULL) or backward, over columns c. */
typedef struct {
    const int32_t *plan;
    const float *w, *bias, *keep;
    int64_t ldw;
    float *inputs, *outputs, *grads, *back;
    int64_t in_stride, out_stride, g_stride, back_stride;
    const int32_t *held;
    int64_t d, ticks;
    Cols c;
} Window;

/* All K ticks forward, then the read-out tick K. Tick k: outputs[k + 1] = W inputs[k] + bias
 * (W over the first rows of the input: [P_k; z_k]); U_{k+1} (its first D rows) += keep ⊙ U_k;
 * P_{k+1} (the first D rows of inputs[k + 1]) = σ(U_{k+1}); then the first held[k] rows of
 * U_{k+1} and P_{k+1} are reset to U_0 and P_0 (layers not started yet). */
static void forward_ticks(const Window *a) {
    for (int64_t k = 0; k < a->ticks; ++k) {
        float *u = a->outputs + (k + 1) * a->out_stride, *p = a->inputs + (k + 1) * a->in_stride;
        gemm_planned(a->plan, a->w, a->ldw, a->bias, a->inputs + k * a->in_stride, u, a->c);
        leak_logistic(u, u - a->out_stride, a->keep, p, a->d, a->c);
        if (a->held[k]) {
            copy_rows(u, a->outputs, a->held[k], a->c);
            copy_rows(p, a->inputs, a->held[k], a->c);
        }
    }
    gemm_planned(a->plan, a->w, a->ldw, a->bias, a->inputs + a->ticks * a->in_stride,
                 a->outputs + (a->ticks + 1) * a->out_stride, a->c);
}

/* All ticks backward, j = K … 0: back[j] = W grads[j + 1] ([∂F/∂P_j; ∂F/∂z_j]); for j > 0,
 * δ_j (the first D rows of grads[j]) = ∂F/∂P_j ⊙ P_j (1 − P_j) + keep ⊙ δ_{j+1}, and its
 * first held[j − 1] rows are 0 (held cells are constants). */
static void backward_ticks(const Window *a) {
    for (int64_t j = a->ticks; j >= 0; --j) {
        float *g = a->back + j * a->back_stride;
        gemm_planned(a->plan, a->w, a->ldw, NULL, a->grads + (j + 1) * a->g_stride, g, a->c);
        if (j == 0) break;
        float *delta = a->grads + j * a->g_stride;
        logistic_leak_grad(delta, g, a->inputs + j * a->in_stride, a->keep, delta + a->g_stride,
                           a->d, a->c);
        if (a->held[j - 1]) zero_rows(delta, a->held[j - 1], a->c);
    }
}

static void *run_window(void *arg) {
    const Window *a = arg;
    if (a->grads) backward_ticks(a);
    else forward_ticks(a);
    return NULL;
}

/* Samples are independent, so `threads` threads each run every tick on their own columns
 * of the batch, in multiples of 16 (the micro-kernel's width), without syncing between
 * ticks. The extra threads live for one call: creating and joining one costs about as much
 * as a tenth of a tick, and nothing outlives the call (no pool to break across fork). */
#define MAX_THREADS 16
static void run_split(Window a, int64_t batch, int64_t threads) {
    if (threads > MAX_THREADS) threads = MAX_THREADS;
    int64_t chunk = (batch + threads - 1) / threads;
    chunk = (chunk + 15) / 16 * 16;
    Window part[MAX_THREADS];
    pthread_t tid[MAX_THREADS];
    int started[MAX_THREADS] = {0};
    int64_t n = 0;
    for (int64_t c0 = 0; c0 < batch; c0 += chunk, ++n) {
        part[n] = a;
        part[n].c = (Cols){batch, c0, c0 + chunk < batch ? c0 + chunk : batch};
    }
    for (int64_t i = 1; i < n; ++i)  /* a thread that cannot start leaves its part to us */
        started[i] = pthread_create(&tid[i], NULL, run_window, &part[i]) == 0;
    run_window(&part[0]);
    for (int64_t i = 1; i < n; ++i) {
        if (started[i]) pthread_join(tid[i], NULL);
        else run_window(&part[i]);
    }
}

void window_forward(const int32_t *plan, const float *w, int64_t ldw, const float *bias,
                    const float *keep, float *inputs, int64_t in_stride, float *outputs,
                    int64_t out_stride, const int32_t *held, int64_t d, int64_t ticks,
                    int64_t batch, int64_t threads) {
    Window a = {plan, w, bias, keep, ldw, inputs, outputs, NULL, NULL, in_stride, out_stride,
                0, 0, held, d, ticks, {batch, 0, batch}};
    run_split(a, batch, threads);
}

void window_backward(const int32_t *plan, const float *wb, int64_t ldwb, const float *keep,
                     float *grads, int64_t g_stride, float *back, int64_t back_stride,
                     const float *inputs, int64_t in_stride, const int32_t *held, int64_t d,
                     int64_t ticks, int64_t batch, int64_t threads) {
    Window a = {plan, wb, NULL, keep, ldwb, (float *)inputs, NULL, grads, back, in_stride, 0,
                g_stride, back_stride, held, d, ticks, {batch, 0, batch}};
    run_split(a, batch, threads);
}

/* ---- The latent units' elementwise work (posterior, KL and their gradients), eq. 6.
 * Why here: in torch it is about twenty calls per iteration over (K, Z, B) blocks, each
 * paying its dispatch, a third of an Exp. 2 iteration once the tick loops were native.
 * Blocks (K, Z, B) are contiguous; the latent rows inside a tick's input, output and
 * gradient blocks start at row d (z; prior μ) and d + Z (prior log σ), with the tick
 * strides of the loops above. kl_w and mask are (K, Z); mask may be NULL (no N(0, I)
 * prior at any step). */

static inline float tanh_approx(float x) { return 2.0f * logistic(2.0f * x) - 1.0f; }

/* μq = tanh(A^μ), log σq = clip(A^σ), σq = e^{log σq}, z = μq + σq ε (into the inputs). */
void latent_forward(const float *restrict a, const float *restrict eps,
                    float *restrict mu_q, float *restrict log_q, float *restrict sig_q,
                    float *restrict inputs, int64_t in_stride, int64_t d, int64_t ticks,
                    int64_t z, int64_t batch, float lo, float hi) {
    const int64_t n = ticks * z * batch;
    for (int64_t k = 0; k < ticks; ++k)
        for (int64_t i = 0; i < z; ++i) {
            const int64_t o = (k * z + i) * batch;
            float *restrict zin = inputs + k * in_stride + (d + i) * batch;
            for (int64_t b = 0; b < batch; ++b) {
                const float m = tanh_approx(a[o + b]);
                float l = a[n + o + b];
                l = l < lo ? lo : (l > hi ? hi : l);
                const float s = exp_approx(l);
                mu_q[o + b] = m, log_q[o + b] = l, sig_q[o + b] = s;
                zin[b] = m + s * eps[o + b];
            }
        }
}

/* The prior from the outputs (μp = tanh(·), log σp, both 0 where mask is 0) and the KL of
 * every latent, kl = log σp − log σq + ½ (σq² + (μq − μp)²) / σp² − ½, with what the
 * backward needs; per_seq[b] = Σ_k,i kl_w · kl. */
void latent_kl(const float *restrict outputs, int64_t out_stride, int64_t d,
               const float *restrict mask, const float *restrict kl_w,
               const float *restrict mu_q, const float *restrict log_q,
               const float *restrict sig_q, float *restrict mu_p, float *restrict inv_var_p,
               float *restrict diff, float *restrict var_q, float *restrict ratio,
               float *restrict kl, float *restrict per_seq, int64_t ticks, int64_t z,
               int64_t batch) {
    for (int64_t b = 0; b < batch; ++b) per_seq[b] = 0.0f;
    for (int64_t k = 0; k < ticks; ++k)
        for (int64_t i = 0; i < z; ++i) {
            const int64_t o = (k * z + i) * batch;
            const float *restrict pm = outputs + (k + 1) * out_stride + (d + i) * batch;
            const float *restrict pl = pm + z * batch;
            const float keep = mask ? mask[k * z + i] : 1.0f, w = kl_w[k * z + i];
            for (int64_t b = 0; b < batch; ++b) {
                const float mp = tanh_approx(pm[b]) * keep, lp = pl[b] * keep;
                const float iv = exp_approx(-2.0f * lp), df = mu_q[o + b] - mp;
                const float vq = sig_q[o + b] * sig_q[o + b], r = (vq + df * df) * iv;
                const float kv = lp - log_q[o + b] + 0.5f * r - 0.5f;
                mu_p[o + b] = mp, inv_var_p[o + b] = iv, diff[o + b] = df;
                var_q[o + b] = vq, ratio[o + b] = r, kl[o + b] = kv;
                per_seq[b] += w * kv;
            }
        }
}

/* Before the backward ticks: ∂F/∂μq from the KL (scale · kl_w · (μq − μp) / σp²), and the
 * prior heads' gradients into the gradient blocks: −∂F/∂μq (1 − μp²) for the pre-tanh
 * prior μ, scale · kl_w · (1 − ratio) for log σp, both 0 where mask is 0. */
void latent_grad_prior(float scale, const float *restrict kl_w, const float *restrict mask,
                       const float *restrict diff, const float *restrict inv_var_p,
                       const float *restrict mu_p, const float *restrict ratio,
                       float *restrict g_mu_q, float *restrict grads, int64_t g_stride,
                       int64_t d, int64_t ticks, int64_t z, int64_t batch) {
    for (int64_t k = 0; k < ticks; ++k)
        for (int64_t i = 0; i < z; ++i) {
            const int64_t o = (k * z + i) * batch;
            float *restrict gm = grads + (k + 1) * g_stride + (d + i) * batch;
            float *restrict gl = gm + z * batch;
            const float w = scale * kl_w[k * z + i], keep = mask ? mask[k * z + i] : 1.0f;
            for (int64_t b = 0; b < batch; ++b) {
                const float g = diff[o + b] * inv_var_p[o + b] * w;
                g_mu_q[o + b] = g;
                gm[b] = -g * (1.0f - mu_p[o + b] * mu_p[o + b]) * keep;
                gl[b] = (1.0f - ratio[o + b]) * w * keep;
            }
        }
}

/* After the backward ticks: the gradient of A, from the KL's and from z's (∂F/∂z in the
 * back blocks): ∂A^μ = (∂F/∂μq + ∂F/∂z)(1 − μq²); ∂A^σ = scale · kl_w (σq² / σp² − 1) +
 * ∂F/∂z ε σq where lo < A^σ < hi, else 0 (the clip). grad is (2, K, Z, B). */
void latent_grad_a(float scale, const float *restrict kl_w, const float *restrict back,
                   int64_t back_stride, int64_t d, const float *restrict g_mu_q,
                   const float *restrict mu_q, const float *restrict var_q,
                   const float *restrict inv_var_p, const float *restrict eps,
                   const float *restrict sig_q, const float *restrict a,
                   float *restrict grad, int64_t ticks, int64_t z, int64_t batch, float lo,
                   float hi) {
    const int64_t n = ticks * z * batch;
    for (int64_t k = 0; k < ticks; ++k)
        for (int64_t i = 0; i < z; ++i) {
            const int64_t o = (k * z + i) * batch;
            const float *restrict gz = back + k * back_stride + (d + i) * batch;
            const float w = scale * kl_w[k * z + i];
            for (int64_t b = 0; b < batch; ++b) {
                const float mq = mu_q[o + b], al = a[n + o + b];
                grad[o + b] = (g_mu_q[o + b] + gz[b]) * (1.0f - mq * mq);
                const float gs = (var_q[o + b] * inv_var_p[o + b] - 1.0f) * w
                                 + gz[b] * eps[o + b] * sig_q[o + b];
                grad[n + o + b] = (al > lo && al < hi) ? gs : 0.0f;
            }
        }
}

/* −log p(x_t | d_t) of the read-outs against the targets, and its gradient, for
 * T steps: linear heads Gaussian with precision k = precision[h] (½ k err², gradient
 * k err), tanh heads the same on tanh of the read-out, softmax heads categorical
 * (−Σ want log p, gradient p Σ want − want), each step's and sample's value times
 * weight[t, b] if weight is not NULL. heads: n_heads triples (first channel, size,
 * kind: 0 linear, 1 softmax, 2 tanh); precision: one per head. The read-outs of step t sit at out + t · out_stride, their
 * gradients at g + t · g_stride, both (O, B) row-major; target (T, O, B); rec (T, B). */
void likelihood(const float *restrict out, int64_t out_stride, const float *restrict target,
                const float *restrict weight, float *restrict g, int64_t g_stride,
                float *restrict rec, const int32_t *restrict heads,
                const float *restrict precision, int64_t n_heads,
                int64_t steps, int64_t obs, int64_t batch) {
    for (int64_t t = 0; t < steps; ++t) {
        const float *raw = out + t * out_stride, *want = target + t * obs * batch;
        float *grad = g + t * g_stride, *r = rec + t * batch;
        for (int64_t b = 0; b < batch; ++b) r[b] = 0.0f;
        for (int64_t h = 0; h < n_heads; ++h) {
            const int64_t c0 = heads[3 * h], size = heads[3 * h + 1];
            const float k = precision[h];
            if (heads[3 * h + 2] == 0) {  /* linear: Gaussian on the read-out */
                for (int64_t c = c0; c < c0 + size; ++c)
                    for (int64_t b = 0; b < batch; ++b) {
                        const float e = raw[c * batch + b] - want[c * batch + b];
                        grad[c * batch + b] = k * e;
                        r[b] += 0.5f * k * e * e;
                    }
                continue;
            }
            if (heads[3 * h + 2] == 2) {  /* tanh: Gaussian on tanh of the read-out */
                for (int64_t c = c0; c < c0 + size; ++c)
                    for (int64_t b = 0; b < batch; ++b) {
                        const float y = tanhf(raw[c * batch + b]);
                        const float e = y - want[c * batch + b];
                        grad[c * batch + b] = k * e * (1.0f - y * y);
                        r[b] += 0.5f * k * e * e;
                    }
                continue;
            }
            for (int64_t b = 0; b < batch; ++b) {
                float top = raw[c0 * batch + b], total = 0.0f, mass = 0.0f, dot = 0.0f;
                for (int64_t c = c0 + 1; c < c0 + size; ++c)
                    top = raw[c * batch + b] > top ? raw[c * batch + b] : top;
                for (int64_t c = c0; c < c0 + size; ++c) {
                    total += exp_approx(raw[c * batch + b] - top);
                    mass += want[c * batch + b];
                    dot += want[c * batch + b] * raw[c * batch + b];
                }
                const float lse = top + logf(total);
                r[b] -= dot - mass * lse;  /* Σ want log p = Σ want raw − Σ want · lse */
                for (int64_t c = c0; c < c0 + size; ++c)
                    grad[c * batch + b] = exp_approx(raw[c * batch + b] - lse) * mass
                                          - want[c * batch + b];
            }
        }
        if (weight)
            for (int64_t b = 0; b < batch; ++b) {
                const float w = weight[t * batch + b];
                r[b] *= w;
                for (int64_t c = 0; c < obs; ++c) grad[c * batch + b] *= w;
            }
    }
}
