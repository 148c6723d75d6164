// pcg on the device: block-Jacobi preconditioned CG with device-side
// termination, batched over trajectories. Once per solve the composed band
// is written out row by row (its nonzeros only: the frame's own block and
// the same joint's couplings to the KFR frames either side) and every
// superblock's damped diagonal block is inverted, so a CG step is a short
// sparse row product and a dense M x M product per row: no band entry is
// recomposed inside the iteration.

struct Cg {
    real* pc;        // inverse of each superblock's damped diagonal block, lower-packed, MP each
    double* rows;    // composed band rows: nonzero e (ROW_NZ of them) of global row g at e * n + g
    double* r;       // residual, two buffers of n (current and next, by step parity)
    double* dir;     // search direction, two buffers of n likewise
    double* z;       // P^-1 r
    double* ad;      // A dir (A x at the start)
    double* partial;  // 3 per thread block
    double* rz;       // per trajectory
    double* alpha;    // step length; the warm start's scale at the start
    double* beta;
    double* target;
    int* active;
    int* iterations;  // CG iterations summed over the solve (reset at LM iteration 0), per trajectory
    int max_iterations;
    double tolerance;
    int blocks_x;  // thread blocks per trajectory in the row kernels
    long n;        // unknowns over the batch
};

// Sums K values over the thread block; every thread gets the sums.
template <int K>
__device__ inline void block_sum(double (&v)[K]) {
    __shared__ double red[K][32];
#pragma unroll
    for (int c = 0; c < K; ++c)
        for (int o = 16; o > 0; o /= 2) v[c] += __shfl_xor_sync(0xffffffffu, v[c], o);
    __syncthreads();  // the previous sum's reads are done
    if (threadIdx.x % 32 == 0)
        for (int c = 0; c < K; ++c) red[c][threadIdx.x / 32] = v[c];
    __syncthreads();
    for (int c = 0; c < K; ++c) {
        double s = 0;
        for (int w = 0; w < (int)blockDim.x / 32; ++w) s += red[c][w];
        v[c] = s;
    }
}

// Thread block partials of the row kernels, summed per trajectory (one
// thread block per trajectory); every thread gets the sums.
template <int K>
__device__ inline void trajectory_sum(const Cg& cg, int b, double (&v)[K]) {
    for (int c = 0; c < K; ++c) v[c] = 0;
    for (int i = threadIdx.x; i < cg.blocks_x; i += blockDim.x)
        for (int c = 0; c < K; ++c) v[c] += cg.partial[((long)b * cg.blocks_x + i) * 3 + c];
    block_sum(v);
}

template <int K>
__device__ inline void store_partial(const Cg& cg, double (&v)[K]) {
    block_sum(v);
    if (threadIdx.x == 0)
        for (int c = 0; c < K; ++c) cg.partial[((long)blockIdx.y * gridDim.x + blockIdx.x) * 3 + c] = v[c];
}

// The thread block's copy of the stencil constants, and the composed
// band's per-frame data read from global memory with them.
__shared__ Stencils cg_stencils;

struct CgFrames : GlobalFrames {
    __device__ const Stencils& stencils() const { return cg_stencils; }
};

// Row k of trajectory b is global row row_base(a, b) + k.
__device__ inline long row_base(const Band& a, int b) { return (long)b * a.blocks * M; }

// A composed row's nonzeros: the frame's own joints, then the same joint's
// couplings to frames f - 1 .. f - KFR and f + 1 .. f + KFR (a frame
// couples to at most KFR frames either side: the blocks are KFR frames
// because the longest stencil spans as many). 0 past either end and at
// pinned frames, whose rows are the identity.
#define ROW_NZ (NDOF + 2 * KFR)

// The coupling to the frame o away (o = +-1 .. +-KFR).
__device__ inline int nz_slot(int o) { return NDOF + (o < 0 ? -o - 1 : KFR + o - 1); }

// Row k (frame f = k / NDOF, joint j) of trajectory b of the damped
// composed band. Needs cg_stencils.
__device__ inline void compose_row(const Params& p, const Band& a, int b, int k, double (&e)[ROW_NZ]) {
    int f = k / NDOF, j = k % NDOF;
    double damp = damping_factor(a, b);
    CgFrames d{global_frames(p, a, b)};
    bool free = frame_free(p, f);
#pragma unroll
    for (int u = 0; u < NDOF; ++u) {
        double v = free ? composed_entry(p, d, f, f, j, u) : (u == j ? 1.0 : 0.0);
        e[u] = u == j ? v * damp : v;
    }
#pragma unroll
    for (int o = 1; o <= KFR; ++o) {
        int before = f - o, after = f + o;
        e[nz_slot(-o)] = free && before >= 0 && frame_free(p, before) ? composed_entry(p, d, f, before, j, j) : 0.0;
        e[nz_slot(o)] = free && frame_free(p, after) ? composed_entry(p, d, f, after, j, j) : 0.0;
    }
}

// Row k of trajectory b into cg.rows.
__device__ inline void write_row(const Params& p, const Band& a, const Cg& cg, int b, int k) {
    long g = row_base(a, b) + k;
    double e[ROW_NZ];
    compose_row(p, a, b, k, e);
#pragma unroll
    for (int c = 0; c < ROW_NZ; ++c) cg.rows[c * cg.n + g] = e[c];
}

// (A v) at composed row k of a trajectory of `frames` frames, from its
// nonzeros e; v(kk) gives the trajectory's entry kk.
template <class V>
__device__ inline double row_times(const double (&e)[ROW_NZ], int k, int frames, V v) {
    int f = k / NDOF;
    double y = 0;
#pragma unroll
    for (int u = 0; u < NDOF; ++u) y += e[u] * v(k - k % NDOF + u);
#pragma unroll
    for (int o = 1; o <= KFR; ++o) {
        if (f - o >= 0) y += e[nz_slot(-o)] * v(k - o * NDOF);
        if (f + o < frames) y += e[nz_slot(o)] * v(k + o * NDOF);
    }
    return y;
}

// (A v) at row k of trajectory b; v(kk) gives the trajectory's entry kk.
// Explicit bands (tests, deeper levels) are read as blocks.
template <class V>
__device__ inline double band_times(const Params& p, const Band& a, const Cg& cg, int b, int k, V v) {
    if (a.ed) {
        int i = k / M, t = k % M;
        double y = 0;
        for (int u = 0; u < M; ++u) y += diag_entry(p, a, b, i, t, u) * v(i * M + u);
        if (i > 0)
            for (int u = 0; u < M; ++u) y += lower_entry(p, a, b, i - 1, t, u) * v((i - 1) * M + u);
        if (i + 1 < a.blocks)
            for (int u = 0; u < M; ++u) y += lower_entry(p, a, b, i, u, t) * v((i + 1) * M + u);
        return y;
    }
    long g = row_base(a, b) + k;
    double e[ROW_NZ];
#pragma unroll
    for (int c = 0; c < ROW_NZ; ++c) e[c] = cg.rows[c * cg.n + g];
    return row_times(e, k, a.blocks * KFR, v);
}

// D_i(t, u) of the damped band, from the written rows (composed) or the
// explicit blocks.
__device__ inline double block_entry(const Params& p, const Band& a, const Cg& cg, int b, int i, int t, int u) {
    if (a.ed) return diag_entry(p, a, b, i, t, u);
    long g = row_base(a, b) + (long)i * M + t;
    int o = u / NDOF - t / NDOF;  // u's frame, from t's
    if (o == 0) return cg.rows[(u % NDOF) * cg.n + g];
    if (t % NDOF != u % NDOF) return 0.0;
    return cg.rows[nz_slot(o) * cg.n + g];
}

// One team (row t of the block per thread) inverts superblock i's damped
// diagonal block into cg.pc: Cholesky L with row t in registers (pivot
// and multipliers by shuffle), Y = L^-1 row by row, then P^-1 = Y^T Y.
// entry(t, u) gives D_i(t, u).
template <class E>
__device__ inline void invert_block(const LmState& st, const Band& a, const Cg& cg, int b, int i, int t, unsigned mask,
                                    E entry) {
    real d[M];
#pragma unroll
    for (int u = 0; u < M; ++u) d[u] = t < M && u <= t ? (real)entry(t, u) : (real)0;
    real inv[M], own_inv, bad_pivot;
    int bad = team_cholesky(mask, t, d, inv, own_inv, bad_pivot);
    if (t == 0 && bad >= 0) report_pivot(st, b, i, bad, (double)bad_pivot);
    // Row t of Y: y accumulates sum_k L(t, k) Y(k, .) over the finished rows k < t.
    real y[M];
#pragma unroll
    for (int c = 0; c < M; ++c) y[c] = 0;
#pragma unroll
    for (int k = 0; k < M; ++k) {
        if (t == k) {
#pragma unroll
            for (int c = 0; c <= k; ++c) y[c] = ((c == k ? (real)1 : (real)0) - y[c]) * own_inv;
        }
#pragma unroll
        for (int c = 0; c <= k; ++c) {
            real ykc = __shfl_sync(mask, y[c], k, TEAM);
            if (t > k) y[c] += d[k] * ykc;
        }
    }
    // Row t of P^-1: sum over k >= t of Y(k, t) Y(k, .).
#pragma unroll
    for (int c = 0; c < M; ++c) d[c] = 0;
#pragma unroll
    for (int k = 0; k < M; ++k) {
        real yk[M];
        real ykt = 0;
#pragma unroll
        for (int c = 0; c <= k; ++c) {
            yk[c] = __shfl_sync(mask, y[c], k, TEAM);
            if (c == t) ykt = yk[c];
        }
#pragma unroll
        for (int c = 0; c <= k; ++c) d[c] += ykt * yk[c];
    }
    if (t < M) {
        real* out = cg.pc + ((long)b * a.blocks + i) * MP + t * (t + 1) / 2;
#pragma unroll
        for (int c = 0; c < M; ++c)
            if (c <= t) out[c] = d[c];
    }
}

// (P^-1 r) at rows t[0 .. R) of superblock `block` into z; r(u) gives the
// block's entry u, loaded once for all R rows.
template <int R, class F>
__device__ inline void precondition(const Cg& cg, long block, const int (&t)[R], F r, double (&z)[R]) {
    const real* l = cg.pc + block * MP;
#pragma unroll
    for (int j = 0; j < R; ++j) z[j] = 0;
#pragma unroll
    for (int u = 0; u < M; ++u) {
        double ru = r(u);
#pragma unroll
        for (int j = 0; j < R; ++j)
            z[j] += (double)l[u <= t[j] ? t[j] * (t[j] + 1) / 2 + u : u * (u + 1) / 2 + t[j]] * ru;
    }
}

// ---- The phases of a solve, per row k of trajectory b (b = rhs_scale rhs):
// each adds its row's share of the dot products the next step needs into v.

// A x (x warm from the last solve) into ad; x.Ax, x.b, b.b.
__device__ inline void start_row(const Params& p, const Band& a, const Cg& cg, int b, int k, const double* rhs,
                                 double rhs_scale, const double* x, double (&v)[3]) {
    long base = row_base(a, b);
    double y = band_times(p, a, cg, b, k, [&](int kk) { return x[base + kk]; });
    double bk = rhs_scale * rhs[base + k];
    cg.ad[base + k] = y;
    v[0] += x[base + k] * y;
    v[1] += x[base + k] * bk;
    v[2] += bk * bk;
}

// With the warm start's scale s: x = s x, r = b - s A x, z = P^-1 r; r.z, r.r.
__device__ inline void residual_row(const Band& a, const Cg& cg, int b, int k, const double* rhs, double rhs_scale,
                                    double s, double* x, double (&v)[2]) {
    long base = row_base(a, b), block = (long)b * a.blocks + k / M;
    auto r = [&](long e) { return rhs_scale * rhs[e] - s * cg.ad[e]; };
    double rk = r(base + k);
    const int t[1] = {k % M};
    double zk[1];
    precondition(cg, block, t, [&](int u) { return r(block * M + u); }, zk);
    x[base + k] *= s;
    cg.r[base + k] = rk;
    cg.z[base + k] = zk[0];
    v[0] += rk * zk[0];
    v[1] += rk * rk;
}

// Step `step`: dir = z + beta dir (into the other buffer), ad = A dir; dir.ad.
__device__ inline void direction_row(const Params& p, const Band& a, const Cg& cg, int b, int k, int step,
                                     double beta, double (&v)[1]) {
    long base = row_base(a, b);
    const double* old_dir = cg.dir + (step % 2) * cg.n;
    auto dir = [&](int kk) { return step == 0 ? cg.z[base + kk] : cg.z[base + kk] + beta * old_dir[base + kk]; };
    double y = band_times(p, a, cg, b, k, dir);
    double dk = dir(k);
    cg.dir[((step + 1) % 2) * cg.n + base + k] = dk;
    cg.ad[base + k] = y;
    v[0] += dk * y;
}

// Step `step`: x += alpha dir, r -= alpha ad (into the other buffer), z = P^-1 r; r.z, r.r.
__device__ inline void update_row(const Band& a, const Cg& cg, int b, int k, int step, double alpha, double* x,
                                  double (&v)[2]) {
    long base = row_base(a, b), block = (long)b * a.blocks + k / M;
    const double* old_r = cg.r + (step % 2) * cg.n;
    auto r = [&](long e) { return old_r[e] - alpha * cg.ad[e]; };
    double rk = r(base + k);
    const int t[1] = {k % M};
    double zk[1];
    precondition(cg, block, t, [&](int u) { return r(block * M + u); }, zk);
    x[base + k] += alpha * cg.dir[((step + 1) % 2) * cg.n + base + k];
    cg.r[((step + 1) % 2) * cg.n + base + k] = rk;
    cg.z[base + k] = zk[0];
    v[0] += rk * zk[0];
    v[1] += rk * rk;
}

// ---- Long trajectories: one kernel per phase, rows across the grid
// (x: a thread per row of a trajectory, y: trajectories).

__device__ inline bool row_of(const Band& a, int& b, int& k) {
    b = blockIdx.y;
    k = blockIdx.x * blockDim.x + threadIdx.x;
    return k < a.blocks * M;
}

extern "C" __global__ void cg_rows(Params p, LmState st, int iteration, Band a, Cg cg) {
    if (finished(st, iteration)) return;
    load_stencils(p, cg_stencils);
    __syncthreads();
    int b, k;
    if (row_of(a, b, k) && !a.ed) write_row(p, a, cg, b, k);
}

// x: a team per superblock.
extern "C" __global__ void cg_invert(Params p, LmState st, int iteration, Band a, Cg cg) {
    if (finished(st, iteration)) return;
    int i = (blockIdx.x * blockDim.x + threadIdx.x) / TEAM;
    int b = blockIdx.y;
    if (i < a.blocks)
        invert_block(st, a, cg, b, i, threadIdx.x % TEAM, team_mask(),
                     [&](int t, int u) { return block_entry(p, a, cg, b, i, t, u); });
}

extern "C" __global__ void cg_start(Params p, LmState st, int iteration, Band a, Cg cg, const double* rhs,
                                    double rhs_scale, const double* x) {
    if (finished(st, iteration)) return;
    int b, k;
    double v[3] = {0, 0, 0};
    if (row_of(a, b, k)) start_row(p, a, cg, b, k, rhs, rhs_scale, x, v);
    store_partial(cg, v);
}

// One block per trajectory: the warm start's scale s = x.b / x.Ax (the
// best multiple of the last solution) and the stopping target.
extern "C" __global__ void cg_scale(LmState st, int iteration, Cg cg) {
    if (finished(st, iteration)) return;
    int b = blockIdx.x;
    double v[3];
    trajectory_sum(cg, b, v);
    if (threadIdx.x == 0) {
        cg.alpha[b] = v[0] > 0 ? v[1] / v[0] : 0.0;
        cg.target[b] = cg.tolerance * sqrt(v[2]);
    }
}

extern "C" __global__ void cg_residual(LmState st, int iteration, Band a, Cg cg, const double* rhs,
                                       double rhs_scale, double* x) {
    if (finished(st, iteration)) return;
    int b, k;
    double v[2] = {0, 0};
    if (row_of(a, b, k)) residual_row(a, cg, b, k, rhs, rhs_scale, cg.alpha[b], x, v);
    store_partial(cg, v);
}

// One block per trajectory: first r.z; active while |r| > target.
extern "C" __global__ void cg_init(LmState st, int iteration, Cg cg) {
    if (finished(st, iteration)) return;
    int b = blockIdx.x;
    double v[2];
    trajectory_sum(cg, b, v);
    if (threadIdx.x == 0) {
        if (iteration == 0) cg.iterations[b] = 0;
        cg.rz[b] = v[0];
        cg.beta[b] = 0;
        cg.active[b] = sqrt(v[1]) > cg.target[b] && cg.max_iterations > 0;
    }
}

extern "C" __global__ void cg_matvec(Params p, LmState st, int iteration, Band a, Cg cg, int step) {
    if (finished(st, iteration)) return;
    int b, k;
    double v[1] = {0};
    bool in = row_of(a, b, k);
    if (!cg.active[b]) return;
    if (in) direction_row(p, a, cg, b, k, step, cg.beta[b], v);
    store_partial(cg, v);
}

extern "C" __global__ void cg_alpha(LmState st, int iteration, Cg cg) {
    if (finished(st, iteration)) return;
    int b = blockIdx.x;
    if (!cg.active[b]) return;
    double v[1];
    trajectory_sum(cg, b, v);
    if (threadIdx.x == 0) {
        if (v[0] > 0) {
            cg.alpha[b] = cg.rz[b] / v[0];
        } else {
            cg.alpha[b] = 0;
            cg.active[b] = 0;
        }
    }
}

extern "C" __global__ void cg_update(LmState st, int iteration, Band a, Cg cg, double* x, int step) {
    if (finished(st, iteration)) return;
    int b, k;
    double v[2] = {0, 0};
    bool in = row_of(a, b, k);
    if (!cg.active[b]) return;
    if (in) update_row(a, cg, b, k, step, cg.alpha[b], x, v);
    store_partial(cg, v);
}

// beta, and the device-side stopping test (residual or the step cap).
extern "C" __global__ void cg_beta(LmState st, int iteration, Cg cg, int step) {
    if (finished(st, iteration)) return;
    int b = blockIdx.x;
    if (!cg.active[b]) return;
    double v[2];
    trajectory_sum(cg, b, v);
    if (threadIdx.x == 0) {
        cg.beta[b] = v[0] / cg.rz[b];
        cg.rz[b] = v[0];
        cg.iterations[b] += 1;
        cg.active[b] = sqrt(v[1]) > cg.target[b] && step + 1 < cg.max_iterations;
    }
}

// ---- Short trajectories of a composed band (at most CG_THREADS * CG_ROWS
// / M blocks): the whole solve of one trajectory in one thread block, no
// launch per CG step (explicit bands take the kernels above). Each thread
// keeps its CG_ROWS rows' nonzeros and vector entries in registers; only
// the vectors whose neighbours a row reads (x, then dir; r) go through
// shared memory, and the preconditioner blocks are read from global memory
// (the L1 keeps them), so a CG step touches no other memory. Where M allows,
// a thread's rows lie in one block and share their preconditioner's loads.
#define CG_SAME_BLOCK (M % CG_ROWS == 0)

// Thread threadIdx.x's block and row j (a row past the trajectory when none).
__device__ inline void fused_rows(int (&block)[CG_ROWS], int (&row)[CG_ROWS]) {
#pragma unroll
    for (int j = 0; j < CG_ROWS; ++j) {
        if (CG_SAME_BLOCK) {
            const int per = M / CG_ROWS;
            block[j] = threadIdx.x / per;
            row[j] = threadIdx.x % per + j * per;
        } else {
            int k = threadIdx.x + j * CG_THREADS;
            block[j] = k / M;
            row[j] = k % M;
        }
    }
}

extern "C" __global__ void __launch_bounds__(CG_THREADS)
    cg_fused(Params p, LmState st, int iteration, Band a, Cg cg, const double* rhs, double rhs_scale, double* x) {
    if (finished(st, iteration)) return;
    __shared__ double sh_v[CG_ROWS * CG_THREADS];  // x at the start, then dir
    __shared__ double sh_r[CG_ROWS * CG_THREADS];
    const int b = blockIdx.x, frames = a.blocks * KFR;
    const long base = row_base(a, b);
    load_stencils(p, cg_stencils);
    __syncthreads();
    const CgFrames frame_data{global_frames(p, a, b)};
    for (int i0 = 0; i0 < a.blocks; i0 += CG_THREADS / TEAM) {
        int i = i0 + threadIdx.x / TEAM;
        if (i < a.blocks)
            invert_block(st, a, cg, b, i, threadIdx.x % TEAM, team_mask(),
                         [&](int t, int u) { return diag_entry(p, a, frame_data, b, i, t, u); });
    }
    int blk[CG_ROWS], t[CG_ROWS], k[CG_ROWS];
    bool in[CG_ROWS];
    fused_rows(blk, t);
#pragma unroll
    for (int j = 0; j < CG_ROWS; ++j) {
        k[j] = blk[j] * M + t[j];
        in[j] = blk[j] < a.blocks;
    }
    double e[CG_ROWS][ROW_NZ], xo[CG_ROWS], ro[CG_ROWS], zo[CG_ROWS] = {}, dir[CG_ROWS] = {}, ad[CG_ROWS];
    // ad = A sh_v at the thread's rows; dir.ad (x.Ax at the start).
    auto times = [&](const double (&w)[CG_ROWS]) {
        double sum = 0;
#pragma unroll
        for (int j = 0; j < CG_ROWS; ++j) {
            ad[j] = in[j] ? row_times(e[j], k[j], frames, [&](int kk) { return sh_v[kk]; }) : 0.0;
            sum += w[j] * ad[j];
        }
        return sum;
    };
    // zo = P^-1 r at the thread's rows (r in sh_r); r.z, r.r.
    auto precondition_rows = [&](double (&v)[2]) {
        if (CG_SAME_BLOCK) {
            if (in[0])
                precondition(cg, (long)b * a.blocks + blk[0], t, [&](int u) { return sh_r[blk[0] * M + u]; }, zo);
        } else {
#pragma unroll
            for (int j = 0; j < CG_ROWS; ++j) {
                const int tj[1] = {t[j]};
                double z[1] = {0};
                if (in[j])
                    precondition(cg, (long)b * a.blocks + blk[j], tj, [&](int u) { return sh_r[blk[j] * M + u]; }, z);
                zo[j] = z[0];
            }
        }
#pragma unroll
        for (int j = 0; j < CG_ROWS; ++j) {
            v[0] += ro[j] * zo[j];
            v[1] += ro[j] * ro[j];
        }
    };
    double s3[3] = {0, 0, 0}, s2[2] = {0, 0}, s1[1];
#pragma unroll
    for (int j = 0; j < CG_ROWS; ++j) {
        if (in[j]) compose_row(p, a, b, k[j], e[j]);
        xo[j] = in[j] ? x[base + k[j]] : 0.0;
        ro[j] = in[j] ? rhs_scale * rhs[base + k[j]] : 0.0;
        if (in[j]) sh_v[k[j]] = xo[j];
    }
    __syncthreads();  // x, and the preconditioner's blocks
    // The warm start's scale s = x.b / x.Ax, then r = b - s A x.
    s3[0] = times(xo);
#pragma unroll
    for (int j = 0; j < CG_ROWS; ++j) {
        s3[1] += xo[j] * ro[j];
        s3[2] += ro[j] * ro[j];
    }
    block_sum(s3);
    const double scale = s3[0] > 0 ? s3[1] / s3[0] : 0.0, target = cg.tolerance * sqrt(s3[2]);
#pragma unroll
    for (int j = 0; j < CG_ROWS; ++j) {
        xo[j] *= scale;
        ro[j] -= scale * ad[j];
        if (in[j]) sh_r[k[j]] = ro[j];
    }
    __syncthreads();
    precondition_rows(s2);
    block_sum(s2);
    double rz = s2[0], rr = s2[1], beta = 0;
    int step = 0;
    for (; sqrt(rr) > target && step < cg.max_iterations; ++step) {
#pragma unroll
        for (int j = 0; j < CG_ROWS; ++j) {
            dir[j] = step == 0 ? zo[j] : zo[j] + beta * dir[j];
            if (in[j]) sh_v[k[j]] = dir[j];
        }
        __syncthreads();
        s1[0] = times(dir);
        block_sum(s1);
        if (!(s1[0] > 0)) break;
        const double alpha = rz / s1[0];
#pragma unroll
        for (int j = 0; j < CG_ROWS; ++j) {
            xo[j] += alpha * dir[j];
            ro[j] -= alpha * ad[j];
            if (in[j]) sh_r[k[j]] = ro[j];
        }
        __syncthreads();
        s2[0] = s2[1] = 0;
        precondition_rows(s2);
        block_sum(s2);
        beta = s2[0] / rz;
        rz = s2[0];
        rr = s2[1];
    }
#pragma unroll
    for (int j = 0; j < CG_ROWS; ++j)
        if (in[j]) x[base + k[j]] = xo[j];
    if (threadIdx.x == 0) cg.iterations[b] = (iteration == 0 ? 0 : cg.iterations[b]) + step;
}
