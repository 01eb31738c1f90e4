/* Compiled streaming rollout of Section IV-B for the paper's GRU (eq. 21-25), float32.
 *
 * The same algorithm as wncs_design.rtt.rollout.FastRollout (read its docstring first), in one
 * call per control tick instead of ~100 numpy calls:
 *
 *   - T = tau chains (GRU hidden trajectories from h = 0, one per window start) live in a ring
 *     of T rows; each tick advances all of them with the measured input R[k] (one batched step);
 *   - the oldest chain is then a complete window: y_GRU[k] = V h + c (25);
 *   - the H rollout windows continue copies of the next H oldest chains with the predicted
 *     inputs [y_GRU[k+i-1], .., y_GRU[k], RTT[k], ..] (feedback of Section IV-B), H small steps;
 *   - the completed chain's row is reset to h = 0: it is the fresh chain of the next tick.
 *
 * Layout per node (float32, hidden size n padded to NP, a multiple of 64, with zeros; the padded
 * units stay exactly 0: zero weights give h~ = 0 and h = z h = 0):
 *   weights  Wrz (n, 2 NP) = [U_r^T | U_z^T] and Uh (n, NP) = U_h^T, both panel-major (see
 *            gemm); Win (L + 1, 3 NP) = [W_r^T | W_z^T | W_h^T ; b_r | b_z | b_h]; V (NP);
 *            c (1); the whole block padded to a multiple of 16 floats
 *   state    chains (T, NP), lags (L) newest first padded to a multiple of 16 floats, Gpre
 *            (T, 2 NP): the chains' recurrent gate products for the next measured step
 * The ring head (slot of the oldest chain), the started, prepared and tail flags are in an
 * int32 meta[4]. ``prepare`` computes Gpre ahead (after a tick's result has been used, off the
 * latency path); otherwise ``step`` computes it; the numbers are the same either way. The
 * rollout's first predicted step needs the gate products of the H chains after the oldest,
 * which are the next tick's Gpre rows of those chains: the step stores them there (and zeros
 * for the fresh chain), sets the tail flag, and the next products cover only the other
 * T - H - 1 chains.
 * Every block starts on a multiple of 16 floats; the caller allocates the weights, state and
 * scratch 64-byte aligned (CompiledRollout), so that no vector load straddles two cache lines
 * (the loads tolerate any alignment, at about 15 % of a tick's time).
 *
 * Transcendentals: sigma(a) = 1 / (1 + e^-a), tanh(a) = 1 - 2 / (e^2a + 1), with a vectorised
 * e^x (Cody-Waite reduction, degree-7 Taylor polynomial: relative error < 1e-8 before rounding);
 * absolute error of sigma and tanh ~1e-7, the float32 rounding level.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#define VL 16
#ifndef RB
#define RB 6 /* rows per register block: RB x 4 accumulators */
#endif
typedef float v16 __attribute__((vector_size(64)));
typedef float v16u __attribute__((vector_size(64), aligned(4)));
typedef int32_t i16 __attribute__((vector_size(64)));

static inline v16 ld(const float *p) { return *(const v16u *)p; }
static inline void st(float *p, v16 v) { *(v16u *)p = v; }
static inline v16 splat(float a) { return (v16){a, a, a, a, a, a, a, a, a, a, a, a, a, a, a, a}; }

static inline v16 vmax(v16 a, v16 b)
{
    i16 m = a > b;
    return (v16)(((i16)a & m) | ((i16)b & ~m));
}

static inline v16 vmin(v16 a, v16 b)
{
    i16 m = a < b;
    return (v16)(((i16)a & m) | ((i16)b & ~m));
}

static inline v16 vexp(v16 x)
{
    x = vmin(vmax(x, splat(-87.0f)), splat(88.0f));
    const v16 magic = splat(12582912.0f); /* 1.5 * 2^23: round to nearest */
    v16 n = (x * splat(1.44269504088896341f) + magic) - magic;
    v16 r = x - n * splat(0.693359375f);         /* ln 2, high part (exact product) */
    r = r - n * splat(-2.12194440e-4f);          /* ln 2, low part */
    v16 p = splat(1.0f / 5040.0f);
    p = p * r + splat(1.0f / 720.0f);
    p = p * r + splat(1.0f / 120.0f);
    p = p * r + splat(1.0f / 24.0f);
    p = p * r + splat(1.0f / 6.0f);
    p = p * r + splat(0.5f);
    p = p * r + splat(1.0f);
    p = p * r + splat(1.0f);
    i16 e = (__builtin_convertvector(n, i16) + 127) << 23;
    return p * (v16)e;
}

static inline v16 vsigmoid(v16 a) { return splat(1.0f) / (splat(1.0f) + vexp(-a)); }
static inline v16 vtanh(v16 a) { return splat(1.0f) - splat(2.0f) / (vexp(a + a) + splat(1.0f)); }

/* Y[b, 0:64] = bias[0:64] + X[b, :K] @ Wp[:K, 0:64] for NB rows (1..RB), Wp one packed
 * column panel (K, 64), contiguous. X row stride ldx, Y row stride ldy. NB is a compile-time
 * constant after inlining, so the NB x 4 accumulators stay in registers. */
static inline __attribute__((always_inline)) void
block(const float *X, int ldx, const int NB, const float *Wp, int K, const float *bias,
      float *Y, int ldy)
{
    v16 a[RB][4];
    for (int r = 0; r < NB; r++)
        for (int v = 0; v < 4; v++)
            a[r][v] = ld(bias + VL * v);
    const float *w = Wp;
    for (int k = 0; k < K; k++, w += 64) {
        v16 w0 = ld(w), w1 = ld(w + VL), w2 = ld(w + 2 * VL), w3 = ld(w + 3 * VL);
        for (int r = 0; r < NB; r++) {
            v16 x = splat(X[r * ldx + k]);
            a[r][0] += x * w0;
            a[r][1] += x * w1;
            a[r][2] += x * w2;
            a[r][3] += x * w3;
        }
    }
    for (int r = 0; r < NB; r++)
        for (int v = 0; v < 4; v++)
            st(Y + r * ldy + VL * v, a[r][v]);
}

/* block() for 1 or 2 rows: two accumulator sets over even and odd k, so that 8 or 16
 * independent FMA chains hide the FMA latency (4 would leave half the FMA units idle). */
static inline __attribute__((always_inline)) void
block_small(const float *X, int ldx, const int NB, const float *Wp, int K, const float *bias,
            float *Y, int ldy)
{
    v16 a[2][2][4];
    for (int r = 0; r < NB; r++)
        for (int v = 0; v < 4; v++) {
            a[0][r][v] = ld(bias + VL * v);
            a[1][r][v] = splat(0.0f);
        }
    const float *w = Wp;
    int k = 0;
    for (; k + 2 <= K; k += 2, w += 128) {
        for (int e = 0; e < 2; e++) {
            v16 w0 = ld(w + 64 * e), w1 = ld(w + 64 * e + VL), w2 = ld(w + 64 * e + 2 * VL),
                w3 = ld(w + 64 * e + 3 * VL);
            for (int r = 0; r < NB; r++) {
                v16 x = splat(X[r * ldx + k + e]);
                a[e][r][0] += x * w0;
                a[e][r][1] += x * w1;
                a[e][r][2] += x * w2;
                a[e][r][3] += x * w3;
            }
        }
    }
    if (k < K)
        for (int r = 0; r < NB; r++) {
            v16 x = splat(X[r * ldx + k]);
            for (int v = 0; v < 4; v++)
                a[0][r][v] += x * ld(w + VL * v);
        }
    for (int r = 0; r < NB; r++)
        for (int v = 0; v < 4; v++)
            st(Y + r * ldy + VL * v, a[0][r][v] + a[1][r][v]);
}

/* Y (B, N) = bias + X (B, K) @ W (K, N), N a multiple of 64, W stored panel-major
 * (N / 64, K, 64): a panel is contiguous (a (K, N) row-major W with N = 128 or 256 would put
 * a panel's rows 512 or 1024 bytes apart, all in a few L1 sets: conflict misses halve the
 * speed). The panel loop is outer: a panel (~30 KB) stays in L1 across the row blocks. */
static void gemm(const float *X, int ldx, int B, const float *W, int K, int N,
                 const float *bias, float *Y, int ldy)
{
    for (int j0 = 0; j0 < N; j0 += 64) {
        const float *Wp = W + (Py_ssize_t)j0 * K, *bj = bias + j0;
        float *Yj = Y + j0;
        /* row blocks as even as possible (50 = 6 x 5 + 5 x 4, 7 = 4 + 3): a block of 1 or 2
         * rows has too few independent accumulators to hide the FMA latency */
        const int nblk = (B + RB - 1) / RB;
        for (int blk = 0, b = 0; blk < nblk; blk++) {
            const int nb = (B - b + (nblk - blk) - 1) / (nblk - blk);
            const float *Xb = X + b * ldx;
            float *Yb = Yj + b * ldy;
            b += nb;
            switch (nb) {
#if RB > 5
            case 6: block(Xb, ldx, 6, Wp, K, bj, Yb, ldy); break;
#endif
#if RB > 4
            case 5: block(Xb, ldx, 5, Wp, K, bj, Yb, ldy); break;
#endif
            case 4: block(Xb, ldx, 4, Wp, K, bj, Yb, ldy); break;
            case 3: block(Xb, ldx, 3, Wp, K, bj, Yb, ldy); break;
            case 2: block_small(Xb, ldx, 2, Wp, K, bj, Yb, ldy); break;
            case 1: block_small(Xb, ldx, 1, Wp, K, bj, Yb, ldy); break;
            default: break;
            }
        }
    }
}

typedef struct {
    int n, NP, L, T, H;
    const float *Wrz, *Uh, *Win, *V;
    float c;
} node_w;

/* One batched GRU step (21)-(24) of B rows of Hs (stride NP), in place, with the input
 * projection P (3 NP) = W R + b. G (B, 2 NP) and Q (B, NP) are scratch. With Gpre (B, 2 NP) =
 * Hs @ [U_r^T | U_z^T] already computed (zero bias, see ``prepare``), the first matmul is
 * skipped and the gates are sigma(Gpre + P). */
static void gru_rows(const node_w *m, float *Hs, int B, const float *P, const float *Gpre,
                     float *G, float *Q)
{
    const int NP = m->NP, n = m->n;
    const float *Ga = Gpre ? Gpre : G;
    if (!Gpre)
        gemm(Hs, NP, B, m->Wrz, n, 2 * NP, P, G, 2 * NP);
    for (int b = 0; b < B; b++) {
        const float *ga = Ga + b * 2 * NP;
        float *g = G + b * 2 * NP, *h = Hs + b * NP, *q = Q + b * NP;
        for (int j = 0; j < NP; j += VL) {
            v16 ar = ld(ga + j), az = ld(ga + NP + j);
            if (Gpre) {
                ar += ld(P + j);
                az += ld(P + NP + j);
            }
            v16 r = vsigmoid(ar);                         /* (21) */
            st(g + NP + j, vsigmoid(az));                 /* (22) */
            st(q + j, r * ld(h + j));                     /* reset before U_h */
        }
    }
    gemm(Q, NP, B, m->Uh, n, NP, P + 2 * NP, G, 2 * NP);  /* a_h into G[:, :NP] */
    for (int b = 0; b < B; b++) {
        float *g = G + b * 2 * NP, *h = Hs + b * NP;
        for (int j = 0; j < NP; j += VL) {
            v16 ht = vtanh(ld(g + j));                    /* (23) */
            v16 z = ld(g + NP + j);
            st(h + j, ht + z * (ld(h + j) - ht));         /* (24) */
        }
    }
}

/* P (3 NP) = b + sum_l lag[l] Win[l] */
static void project(const node_w *m, const float *lag, float *P)
{
    const int N3 = 3 * m->NP, L = m->L;
    const float *bias = m->Win + L * N3;
    for (int j = 0; j < N3; j += VL) {
        v16 a = ld(bias + j);
        for (int l = 0; l < L; l++)
            a += splat(lag[l]) * ld(m->Win + l * N3 + j);
        st(P + j, a);
    }
}

static float out(const node_w *m, const float *h)   /* (25) */
{
    v16 a = splat(0.0f);
    for (int j = 0; j < m->NP; j += VL)
        a += ld(m->V + j) * ld(h + j);
    float s = 0.0f;
    for (int i = 0; i < VL; i++)
        s += a[i];
    return s + m->c;
}

/* Gpre (T, 2 NP) = chains @ [U_r^T | U_z^T]: the part of the next measured step that does not
 * depend on the next sample (2/3 of its multiply-adds). zero: 2 NP zeros (the bias). With
 * tail set, the last tick left the rows of slots head .. head + H - 1 and head - 1 (the fresh
 * chain): only the T - H - 1 slots head + H .. head - 2 (mod T) are computed. */
static void recurrent_products(const node_w *m, const float *chains, float *Gpre,
                               const float *zero, int head, int tail)
{
    const int NP = m->NP, T = m->T;
    if (!tail) {
        gemm(chains, NP, T, m->Wrz, m->n, 2 * NP, zero, Gpre, 2 * NP);
        return;
    }
    const int s0 = (head + m->H) % T, cnt = T - m->H - 1, c1 = cnt < T - s0 ? cnt : T - s0;
    if (c1 > 0)
        gemm(chains + (Py_ssize_t)s0 * NP, NP, c1, m->Wrz, m->n, 2 * NP, zero,
             Gpre + (Py_ssize_t)s0 * 2 * NP, 2 * NP);
    if (cnt > c1)
        gemm(chains, NP, cnt - c1, m->Wrz, m->n, 2 * NP, zero, Gpre, 2 * NP);
}

/* The measured step, always as sigma(Gpre + P): the numbers do not depend on whether Gpre was
 * computed ahead (``prepare``) or here. */
static void measured_step(const node_w *m, float *chains, float *lags, float *Gpre, int have_pre,
                          int head, int tail, float x, float *P, float *G, float *Q,
                          const float *zero)
{
    if (!have_pre)
        recurrent_products(m, chains, Gpre, zero, head, tail);
    memmove(lags + 1, lags, (size_t)(m->L - 1) * sizeof(float));
    lags[0] = x;
    project(m, lags, P);
    gru_rows(m, chains, m->T, P, Gpre, G, Q);
}

static void reset_oldest(const node_w *m, float *chains, int head)
{
    memset(chains + (size_t)head * m->NP, 0, (size_t)m->NP * sizeof(float));
}

static Py_ssize_t rup16(Py_ssize_t a) { return (a + 15) / 16 * 16; }

/* step (mode 0): one tick; prepare (mode 1): the recurrent products of the next tick's
 * measured step (Gpre), to be called after the tick's result has been used. */
static PyObject *run(PyObject *args, int mode)
{
    Py_buffer wb, sb, mb, xb, yb, kb;
    int M, n, NP, L, T, H;
    if (!PyArg_ParseTuple(args, "y*w*w*y*w*w*iiiiii", &wb, &sb, &mb, &xb, &yb, &kb,
                          &M, &n, &NP, &L, &T, &H))
        return NULL;
    PyObject *ret = NULL;
    const Py_ssize_t wsz = rup16((Py_ssize_t)n * 2 * NP + (Py_ssize_t)n * NP
                                 + (Py_ssize_t)(L + 1) * 3 * NP + NP + 1);
    const Py_ssize_t ssz = (Py_ssize_t)T * 3 * NP + rup16(L);
    const Py_ssize_t ksz = (Py_ssize_t)T * 3 * NP + 5 * NP + (Py_ssize_t)H * NP;
    if (M < 1 || n < 1 || NP % 64 || NP < n || L < 1 || L > 32 || T < 1 || H < 0 || H >= T
        || H > 63 || wb.len < M * wsz * 4 || sb.len < M * ssz * 4 || mb.len < 16
        || xb.len < M * 8 || yb.len < M * (H + 1) * 8 || kb.len < ksz * 4) {
        PyErr_SetString(PyExc_ValueError, "_gru: buffer sizes or shapes out of range "
                        "(n_lags <= 32, 0 <= H < tau, H <= 63)");
        goto done;
    }
    {
        const float *W = wb.buf;
        float *S = sb.buf, *scr = kb.buf;
        int32_t *meta = mb.buf;   /* head, started, prepared, tail */
        const double *x = xb.buf;
        double *y = yb.buf;
        float *G = scr, *Q = G + (Py_ssize_t)T * 2 * NP, *P = Q + (Py_ssize_t)T * NP;
        float *Ht = P + 3 * NP, *zero = Ht + (Py_ssize_t)H * NP, lag[32], yy[64];
        memset(zero, 0, (size_t)2 * NP * sizeof(float));
        Py_BEGIN_ALLOW_THREADS
        for (int mi = 0; mi < M; mi++) {
            const float *w = W + mi * wsz;
            node_w m = {n, NP, L, T, H, w, w + n * 2 * NP, w + n * 3 * NP,
                        w + n * 3 * NP + (L + 1) * 3 * NP, 0.0f};
            m.c = m.V[NP];
            float *chains = S + mi * ssz, *lags = chains + (Py_ssize_t)T * NP;
            float *Gpre = lags + rup16(L);
            if (mode == 1) {
                if (meta[1] && !meta[2])
                    recurrent_products(&m, chains, Gpre, zero, meta[0], meta[3]);
                continue;
            }
            float xm = (float)x[mi];
            int head = meta[0], pre = meta[1] && meta[2], tail = meta[1] && meta[3];
            if (!meta[1]) {           /* first sample: the RTT is taken as constant before it */
                memset(chains, 0, (size_t)T * NP * sizeof(float));
                for (int l = 0; l < L; l++)
                    lags[l] = xm;
                head = 0;
                for (int p = 0; p < T - 1; p++) {
                    measured_step(&m, chains, lags, Gpre, 0, head, 0, xm, P, G, Q, zero);
                    reset_oldest(&m, chains, head);
                    head = (head + 1) % T;
                }
            }
            measured_step(&m, chains, lags, Gpre, pre, head, tail, xm, P, G, Q, zero);
            yy[0] = out(&m, chains + (Py_ssize_t)head * NP);
            /* rollout rows: row q continues window H - q (windows i..H = rows 0..H-i) */
            for (int q = 0; q < H; q++)
                memcpy(Ht + (Py_ssize_t)q * NP, chains + (Py_ssize_t)((head + H - q) % T) * NP,
                       (size_t)NP * sizeof(float));
            for (int i = 1; i <= H; i++) {
                for (int l = 0; l < L; l++)
                    lag[l] = l < i ? yy[i - 1 - l] : lags[l - i];
                project(&m, lag, P);
                if (i == 1) {
                    /* the rows' gate products, zero bias: also the next tick's Gpre rows of
                     * these chains (row q is slot head + H - q); gru_rows reads them from G
                     * as its Gpre (it reads a row's products before writing that row) */
                    gemm(Ht, NP, H, m.Wrz, n, 2 * NP, zero, G, 2 * NP);
                    for (int q = 0; q < H; q++)
                        memcpy(Gpre + (Py_ssize_t)((head + H - q) % T) * 2 * NP,
                               G + (Py_ssize_t)q * 2 * NP, (size_t)2 * NP * sizeof(float));
                    gru_rows(&m, Ht, H, P, G, G, Q);
                } else {
                    gru_rows(&m, Ht, H - i + 1, P, NULL, G, Q);
                }
                yy[i] = out(&m, Ht + (Py_ssize_t)(H - i) * NP);
            }
            for (int i = 0; i <= H; i++)
                y[mi * (H + 1) + i] = (double)yy[i];
            reset_oldest(&m, chains, head);   /* the fresh chain: h = 0, products 0 */
            memset(Gpre + (Py_ssize_t)head * 2 * NP, 0, (size_t)2 * NP * sizeof(float));
            if (mi == M - 1) {
                meta[0] = (head + 1) % T;
                meta[1] = 1;
            }
        }
        meta[2] = mode == 1 && meta[1];
        if (mode == 0)
            meta[3] = 1;
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    ret = Py_None;
done:
    PyBuffer_Release(&wb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&mb);
    PyBuffer_Release(&xb);
    PyBuffer_Release(&yb);
    PyBuffer_Release(&kb);
    return ret;
}

static PyObject *step(PyObject *self, PyObject *args) { return run(args, 0); }
static PyObject *prepare(PyObject *self, PyObject *args) { return run(args, 1); }

static PyMethodDef methods[] = {
    {"step", step, METH_VARARGS,
     "step(weights, state, meta, x, y, scratch, M, n, NP, L, T, H): one tick of the rollout"},
    {"prepare", prepare, METH_VARARGS,
     "prepare(same arguments): precompute the next tick's recurrent products (optional)"},
    {NULL, NULL, 0, NULL}};

/* one source, two modules: _gru (the architecture's baseline) and, on x86-64, _gru_v4 built
 * with -march=x86-64-v4 -DWNCS_GRU_NAME=_gru_v4 (setup.py); gru_rollout imports _gru_v4 only
 * on a CPU with the x86-64-v4 (AVX-512) features */
#ifndef WNCS_GRU_NAME
#define WNCS_GRU_NAME _gru
#endif
#define WNCS_CAT2(a, b) a##b
#define WNCS_CAT(a, b) WNCS_CAT2(a, b)
#define WNCS_STR2(a) #a
#define WNCS_STR(a) WNCS_STR2(a)
static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, WNCS_STR(WNCS_GRU_NAME),
                                    "Compiled float32 GRU rollout (see _gru.c).", -1, methods};

PyMODINIT_FUNC WNCS_CAT(PyInit_, WNCS_GRU_NAME)(void) { return PyModule_Create(&module); }
