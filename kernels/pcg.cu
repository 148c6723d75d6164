// pcg on the device: block-Jacobi preconditioned CG with device-side
// termination, batched over trajectories.

struct Cg {
    real* pc;        // Cholesky factor of each superblock's damped diagonal block, MP each
    double* r;
    double* z;
    double* dir;
    double* ad;      // A dir
    double* partial;  // 2 per thread block
    double* rz;       // per trajectory
    double* alpha;
    double* target;
    int* active;
    int* iterations;  // CG iterations summed over the solve (reset at LM iteration 0), per trajectory
    int max_iterations;
    double tolerance;
    int blocks_x;  // thread blocks per trajectory in the vector kernels
};

__device__ inline void block_sum2(double a, double c, double* partial) {
    __shared__ double red[2][256];
    red[0][threadIdx.x] = a;
    red[1][threadIdx.x] = c;
    __syncthreads();
    for (int w = blockDim.x / 2; w > 0; w /= 2) {
        if (threadIdx.x < w) {
            red[0][threadIdx.x] += red[0][threadIdx.x + w];
            red[1][threadIdx.x] += red[1][threadIdx.x + w];
        }
        __syncthreads();
    }
    if (threadIdx.x == 0) {
        long slot = ((long)blockIdx.y * gridDim.x + blockIdx.x) * 2;
        partial[slot] = red[0][0];
        partial[slot + 1] = red[1][0];
    }
}

__device__ inline void trajectory_sum2(const Cg& cg, int b, double* out0, double* out1) {
    __shared__ double red[2][256];
    double a = 0, c = 0;
    for (int i = threadIdx.x; i < cg.blocks_x; i += blockDim.x) {
        a += cg.partial[((long)b * cg.blocks_x + i) * 2];
        c += cg.partial[((long)b * cg.blocks_x + i) * 2 + 1];
    }
    red[0][threadIdx.x] = a;
    red[1][threadIdx.x] = c;
    __syncthreads();
    for (int w = blockDim.x / 2; w > 0; w /= 2) {
        if (threadIdx.x < w) {
            red[0][threadIdx.x] += red[0][threadIdx.x + w];
            red[1][threadIdx.x] += red[1][threadIdx.x + w];
        }
        __syncthreads();
    }
    *out0 = red[0][0];
    *out1 = red[1][0];
}

// (A x) at row t of block i of trajectory b, damped. A composed band is
// read in its frame form: the per-frame block plus the joint-diagonal
// stencil and velocity-limit couplings of the neighbouring frames.
__device__ inline double band_row(const Params& p, const Band& a, int b, int i, int t, const double* x) {
    const double* xb = x + (long)b * a.blocks * M;
    double v = 0;
    if (!a.ed) {
        int f = i * KFR + t / NDOF, j = t % NDOF;
        double lam = a.lambda ? a.lambda[b] : 0.0;
        GlobalFrames d = global_frames(p, a, b);
        if (!frame_free(p, f)) return (1.0 + lam) * xb[(long)f * NDOF + j];
        int o = 1;
        for (int st = 0; st < NSTENCIL; ++st) o = max(o, p.order[st]);
        for (int fc = max(f - o, 0); fc <= min(f + o, p.frames - 1); ++fc) {
            if (!frame_free(p, fc)) continue;
            if (fc == f) {
                for (int u = 0; u < NDOF; ++u) {
                    double e = composed_entry(p, d, f, f, j, u);
                    v += (u == j ? (1.0 + lam) * e : e) * xb[(long)f * NDOF + u];
                }
            } else {
                v += composed_entry(p, d, f, fc, j, j) * xb[(long)fc * NDOF + j];
            }
        }
        return v;
    }
    for (int u = 0; u < M; ++u) v += diag_entry(p, a, b, i, t, u) * xb[(long)i * M + u];
    if (i > 0)
        for (int u = 0; u < M; ++u) v += lower_entry(p, a, b, i - 1, t, u) * xb[(long)(i - 1) * M + u];
    if (i + 1 < a.blocks)
        for (int u = 0; u < M; ++u) v += lower_entry(p, a, b, i, u, t) * xb[(long)(i + 1) * M + u];
    return v;
}

// z = P^-1 r for one superblock (M unknowns starting at `o`).
__device__ inline void precondition_block(const real* pc, long block, const double* r, double* z, long o) {
    const real* l = pc + block * MP;
    double y[M];
    for (int i = 0; i < M; ++i) {
        double v = r[o + i];
        for (int k = 0; k < i; ++k) v -= l[i * (i + 1) / 2 + k] * y[k];
        y[i] = v / l[i * (i + 1) / 2 + i];
    }
    for (int i = M - 1; i >= 0; --i) {
        double v = y[i];
        for (int k = i + 1; k < M; ++k) v -= l[k * (k + 1) / 2 + i] * y[k];
        y[i] = v / l[i * (i + 1) / 2 + i];
    }
    for (int i = 0; i < M; ++i) z[o + i] = y[i];
}

// The preconditioner of superblock i of trajectory b: Cholesky of its damped
// diagonal block (all of its frames: half the CG steps of per-frame blocks)
// into cg.pc (slot `block`).
__device__ inline void factor_block(const Params& p, const LmState& st, const Band& a, const Cg& cg, int b, int i,
                                    long block) {
    real* l = cg.pc + block * MP;
    for (int c = 0; c < M; ++c) {
        for (int r = c; r < M; ++r) {
            double v = diag_entry(p, a, b, i, r, c);
            for (int q = 0; q < c; ++q) v -= (double)l[r * (r + 1) / 2 + q] * l[c * (c + 1) / 2 + q];
            if (r == c) {
                if (!(v > 0) && atomicCAS(st.error, 0, 1) == 0) {
                    st.error[1] = b;
                    st.error[2] = i * KFR + c / NDOF;
                    st.error[3] = c % NDOF;
                    *st.error_pivot = v;
                }
                l[c * (c + 1) / 2 + c] = (real)sqrt(v);
            } else {
                l[r * (r + 1) / 2 + c] = (real)(v / l[c * (c + 1) / 2 + c]);
            }
        }
    }
}

// Starts CG on superblock i of trajectory b: factors its preconditioner,
// r = rhs_scale rhs - A x, z = P^-1 r, dir = z; adds r.z and r.r into rz, rr.
__device__ inline void start_block(const Params& p, const LmState& st, const Band& a, const Cg& cg, int b, int i,
                                   const double* rhs, double rhs_scale, const double* x, double& rz, double& rr) {
    long block = (long)b * a.blocks + i, o = block * M;
    factor_block(p, st, a, cg, b, i, block);
    for (int t = 0; t < M; ++t) cg.r[o + t] = rhs_scale * rhs[o + t] - band_row(p, a, b, i, t, x);
    precondition_block(cg.pc, block, cg.r, cg.z, o);
    for (int t = 0; t < M; ++t) {
        cg.dir[o + t] = cg.z[o + t];
        rz += cg.r[o + t] * cg.z[o + t];
        rr += cg.r[o + t] * cg.r[o + t];
    }
}

// One CG update of superblock `block`: x += alpha dir, r -= alpha ad,
// z = P^-1 r; adds r.z and r.r into rz, rr.
__device__ inline void update_block(const Cg& cg, long block, double alpha, double* x, double& rz, double& rr) {
    long o = block * M;
    for (int t = 0; t < M; ++t) {
        x[o + t] += alpha * cg.dir[o + t];
        cg.r[o + t] -= alpha * cg.ad[o + t];
    }
    precondition_block(cg.pc, block, cg.r, cg.z, o);
    for (int t = 0; t < M; ++t) {
        rz += cg.r[o + t] * cg.z[o + t];
        rr += cg.r[o + t] * cg.r[o + t];
    }
}

// Grid: x over padded frames of a trajectory (a thread per superblock
// works), y over trajectories. Factors the preconditioner, forms
// r = rhs - A x (x warm from the last solve), z = P^-1 r, dir = z; partials
// of r.z and r.r.
extern "C" __global__ void cg_start(Params p, LmState st, int iteration, Band a, Cg cg, const double* rhs,
                                    double rhs_scale, const double* x) {
    if (finished(st, iteration)) return;
    int b = blockIdx.y;
    int i = blockIdx.x * blockDim.x + threadIdx.x;
    double rz = 0, rr = 0;
    if (i < a.blocks) start_block(p, st, a, cg, b, i, rhs, rhs_scale, x, rz, rr);
    block_sum2(rz, rr, cg.partial);
}

// |rhs|^2 per trajectory, for the stopping target (same grid as cg_start).
extern "C" __global__ void cg_norm(LmState st, int iteration, Band a, Cg cg, const double* rhs) {
    if (finished(st, iteration)) return;
    int b = blockIdx.y;
    int f = blockIdx.x * blockDim.x + threadIdx.x;
    double s = 0;
    if (f < a.blocks * KFR) {
        long o = (long)b * a.blocks * M + (long)f * NDOF;
        for (int j = 0; j < NDOF; ++j) s += rhs[o + j] * rhs[o + j];
    }
    block_sum2(s, 0, cg.partial + (long)a.batch * cg.blocks_x * 2);
}

// One block per trajectory: target and first rz; active while |r| > target.
extern "C" __global__ void cg_init(LmState st, int iteration, Cg cg, int batch) {
    if (finished(st, iteration)) return;
    int b = blockIdx.x;
    double rz, rr, bb, unused;
    trajectory_sum2(cg, b, &rz, &rr);
    Cg shifted = cg;
    shifted.partial = cg.partial + (long)batch * cg.blocks_x * 2;
    __syncthreads();
    trajectory_sum2(shifted, b, &bb, &unused);
    if (threadIdx.x == 0) {
        if (iteration == 0) cg.iterations[b] = 0;
        cg.rz[b] = rz;
        cg.target[b] = cg.tolerance * sqrt(bb);
        cg.active[b] = sqrt(rr) > cg.target[b] && cg.max_iterations > 0;
    }
}

// ad = A dir; partial dir.ad.
extern "C" __global__ void cg_matvec(Params p, LmState st, int iteration, Band a, Cg cg) {
    if (finished(st, iteration)) return;
    int b = blockIdx.y;
    if (!cg.active[b]) return;
    int f = blockIdx.x * blockDim.x + threadIdx.x;
    double pap = 0;
    if (f < a.blocks * KFR) {
        int i = f / KFR, k = f % KFR;
        long o = (long)b * a.blocks * M + (long)f * NDOF;
        for (int j = 0; j < NDOF; ++j) {
            double v = band_row(p, a, b, i, k * NDOF + j, cg.dir);
            cg.ad[o + j] = v;
            pap += cg.dir[o + j] * v;
        }
    }
    block_sum2(pap, 0, cg.partial);
}

extern "C" __global__ void cg_alpha(LmState st, int iteration, Cg cg) {
    if (finished(st, iteration)) return;
    int b = blockIdx.x;
    if (!cg.active[b]) return;
    double pap, unused;
    trajectory_sum2(cg, b, &pap, &unused);
    if (threadIdx.x == 0) {
        if (pap > 0) {
            cg.alpha[b] = cg.rz[b] / pap;
        } else {
            cg.alpha[b] = 0;
            cg.active[b] = 0;
        }
    }
}

// x += alpha dir, r -= alpha ad, z = P^-1 r (a thread per superblock);
// partials of r.z and r.r.
extern "C" __global__ void cg_update(LmState st, int iteration, Band a, Cg cg, double* x) {
    if (finished(st, iteration)) return;
    int b = blockIdx.y;
    if (!cg.active[b]) return;
    int i = blockIdx.x * blockDim.x + threadIdx.x;
    double rz = 0, rr = 0;
    if (i < a.blocks) update_block(cg, (long)b * a.blocks + i, cg.alpha[b], x, rz, rr);
    block_sum2(rz, rr, cg.partial);
}

// beta, and the device-side stopping test.
extern "C" __global__ void cg_beta(LmState st, int iteration, Cg cg) {
    if (finished(st, iteration)) return;
    int b = blockIdx.x;
    if (!cg.active[b]) return;
    double rz, rr;
    trajectory_sum2(cg, b, &rz, &rr);
    if (threadIdx.x == 0) {
        cg.alpha[b] = rz / cg.rz[b];  // beta, kept in alpha's slot until cg_direction
        cg.rz[b] = rz;
        cg.iterations[b] += 1;
        cg.active[b] = 2 * (sqrt(rr) > cg.target[b]);  // 2: direction update pending
    }
}

// dir = z + beta dir while the trajectory continues.
extern "C" __global__ void cg_direction(LmState st, int iteration, Band a, Cg cg) {
    if (finished(st, iteration)) return;
    int b = blockIdx.y;
    int state = cg.active[b];
    if (state == 0) return;
    int f = blockIdx.x * blockDim.x + threadIdx.x;
    if (f < a.blocks * KFR) {
        double beta = cg.alpha[b];
        long o = (long)b * a.blocks * M + (long)f * NDOF;
        for (int j = 0; j < NDOF; ++j) cg.dir[o + j] = cg.z[o + j] + beta * cg.dir[o + j];
    }
}

// Closes one CG iteration: active trajectories stay active below the cap.
extern "C" __global__ void cg_close(LmState st, int iteration, Cg cg, int batch, int cg_iteration) {
    if (finished(st, iteration)) return;
    int b = blockIdx.x * blockDim.x + threadIdx.x;
    if (b >= batch) return;
    if (cg.active[b] == 2) cg.active[b] = cg_iteration + 1 < cg.max_iterations;
}

// Sums three values over the thread block; every thread gets the sums.
__device__ inline void block_reduce3(double* v) {
    __shared__ double red[3][256];
    __syncthreads();
    for (int c = 0; c < 3; ++c) red[c][threadIdx.x] = v[c];
    __syncthreads();
    for (int w = blockDim.x / 2; w > 0; w /= 2) {
        if (threadIdx.x < w)
            for (int c = 0; c < 3; ++c) red[c][threadIdx.x] += red[c][threadIdx.x + w];
        __syncthreads();
    }
    for (int c = 0; c < 3; ++c) v[c] = red[c][0];
}

// The whole CG solve of one trajectory in one thread block (short
// trajectories: no launch per CG step). Same arithmetic as the cg_* chain.
extern "C" __global__ void cg_fused(Params p, LmState st, int iteration, Band a, Cg cg, const double* rhs,
                                    double rhs_scale, double* x) {
    if (finished(st, iteration)) return;
    int b = blockIdx.x;
    int frames = a.blocks * KFR;
    long base = (long)b * a.blocks * M;
    double acc[3] = {0, 0, 0};
    // Per superblock (the preconditioner's unit) where a step needs one.
    for (int i = threadIdx.x; i < a.blocks; i += blockDim.x) {
        start_block(p, st, a, cg, b, i, rhs, rhs_scale, x, acc[0], acc[1]);
        for (long e = base + (long)i * M; e < base + (long)(i + 1) * M; ++e) acc[2] += rhs[e] * rhs[e];
    }
    block_reduce3(acc);
    double rz = acc[0], rr = acc[1], target = cg.tolerance * sqrt(acc[2]);
    int it = 0;
    while (sqrt(rr) > target && it < cg.max_iterations) {
        __syncthreads();
        double pap[3] = {0, 0, 0};
        for (int f = threadIdx.x; f < frames; f += blockDim.x) {
            int i = f / KFR, k = f % KFR;
            long o = base + (long)f * NDOF;
            for (int j = 0; j < NDOF; ++j) {
                double v = band_row(p, a, b, i, k * NDOF + j, cg.dir);
                cg.ad[o + j] = v;
                pap[0] += cg.dir[o + j] * v;
            }
        }
        block_reduce3(pap);
        if (!(pap[0] > 0)) break;
        double alpha = rz / pap[0];
        double next[3] = {0, 0, 0};
        for (int i = threadIdx.x; i < a.blocks; i += blockDim.x)
            update_block(cg, (long)b * a.blocks + i, alpha, x, next[0], next[1]);
        block_reduce3(next);
        double beta = next[0] / rz;
        rz = next[0];
        rr = next[1];
        ++it;
        for (int f = threadIdx.x; f < frames; f += blockDim.x) {
            long o = base + (long)f * NDOF;
            for (int j = 0; j < NDOF; ++j) cg.dir[o + j] = cg.z[o + j] + beta * cg.dir[o + j];
        }
    }
    if (threadIdx.x == 0) cg.iterations[b] = (iteration == 0 ? 0 : cg.iterations[b]) + it;
}
