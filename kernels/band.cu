// The linear backends on the device. Every backend reads the damped band
// through `Band`: composed on the fly from the per-frame systems (the LM's
// level 0) or stored explicitly (SPIKE's reduced systems, tests).

#define TPB (TEAM <= 16 ? 128 : 64)
#define TEAMS (TPB / TEAM)

struct Band {
    const real* ed;  // explicit D_i, column-major M x M per block, or null
    const real* el;  // explicit L_i = A(i + 1, i)
    const double* hf;
    const double* vstep;
    const double* lambda;  // damping of D's diagonal per trajectory, or null
    int batch, blocks;
};

// A segment partition of every trajectory's chain: segment p holds blocks
// [p L, min((p + 1) L, blocks)); all but the last end in a separator.
struct Segments {
    int length, count;
    long origin_scale;  // block j of this level is level-0 block (j + 1) scale - 1
    real* c;            // Cholesky factor of each interior block, lower-packed
    real* sr;           // D_sep - W W^T of the right separator (lower)
    real* sl;           // -sum Z Z^T onto the left separator (lower)
    real* sc;           // S(right separator, left separator)
    double* rr;
    double* rl;
};

__device__ inline bool frame_free(const Params& p, int f) { return f < p.frames && !p.pinned[f]; }

__device__ inline double composed_entry(const Params& p, const Band& a, int b, int fr, int fc, int jr, int jc) {
    if (jr != jc && fr != fc) return 0.0;
    long index = (long)b * p.frames;
    double v = 0.0;
    if (fr == fc) {
        int r = max(jr, jc), c = min(jr, jc);
        v += a.hf[(index + fr) * NP + r * (r + 1) / 2 + c];
    }
    if (jr == jc) {
        v += stencil_h(p, fr, fc, jr);
        if (fr == fc) {
            v += a.vstep[(index + fr) * NDOF + jr];
            if (fr > 0) v += a.vstep[(index + fr - 1) * NDOF + jr];
        } else if (fc == fr + 1) {
            v -= a.vstep[(index + fr) * NDOF + jr];
        } else if (fr == fc + 1) {
            v -= a.vstep[(index + fc) * NDOF + jr];
        }
    }
    return v;
}

// D_i(t, u), damped.
__device__ inline real diag_entry(const Params& p, const Band& a, int b, int i, int t, int u) {
    double v;
    if (a.ed) {
        v = a.ed[((long)b * a.blocks + i) * M * M + (long)u * M + t];
    } else {
        int fr = i * KFR + t / NDOF, fc = i * KFR + u / NDOF;
        if (!frame_free(p, fr) || !frame_free(p, fc))
            v = t == u ? 1.0 : 0.0;
        else
            v = composed_entry(p, a, b, fr, fc, t % NDOF, u % NDOF);
    }
    if (t == u && a.lambda) v *= 1.0 + a.lambda[b];
    return (real)v;
}

// L_i(t, u): row t of block i + 1, column u of block i.
__device__ inline real lower_entry(const Params& p, const Band& a, int b, int i, int t, int u) {
    if (a.el) return a.el[((long)b * a.blocks + i) * M * M + (long)u * M + t];
    if (t % NDOF != u % NDOF) return 0;
    int fr = (i + 1) * KFR + t / NDOF, fc = i * KFR + u / NDOF;
    if (!frame_free(p, fr) || !frame_free(p, fc)) return 0;
    return (real)composed_entry(p, a, b, fr, fc, t % NDOF, u % NDOF);
}

__device__ void report_pivot(const LmState& s, int b, long block0, int row, double pivot) {
    if (atomicCAS(s.error, 0, 1) == 0) {
        s.error[1] = b;
        s.error[2] = (int)(block0 * KFR + row / NDOF);
        s.error[3] = row % NDOF;
        *s.error_pivot = pivot;
    }
}

// One team per segment: block Cholesky of the interior (its factor kept for
// the solve) and elimination of the interior onto its two separators. Row t
// of each block belongs to thread t; thread M carries the right-hand side
// as an extra row, so y = C^-1 b is the same triangular solve as W = L C^-T.
extern "C" __global__ void __launch_bounds__(TPB)
    factor_segments(Params p, LmState st, int iteration, Band a, Segments sg, const double* rhs, double rhs_scale) {
    if (finished(st, iteration)) return;
    __shared__ real sm_d[TEAMS][M][M + 1];
    __shared__ real sm_w[TEAMS][M + 1][M + 1];
    __shared__ real sm_z[TEAMS][M][M + 1];
    int lt = threadIdx.x / TEAM, t = threadIdx.x % TEAM;
    long team = (long)blockIdx.x * TEAMS + lt;
    if (team >= (long)a.batch * sg.count) return;
    unsigned mask = team_mask();
    int b = (int)(team / sg.count), seg = (int)(team % sg.count);
    int first = seg * sg.length;
    int end = min(first + sg.length, a.blocks);
    bool has_right = seg + 1 < sg.count, has_left = seg > 0;
    int last = has_right ? end - 1 : end;
    real(*D)[M + 1] = sm_d[lt];
    real(*W)[M + 1] = sm_w[lt];
    real(*Z)[M + 1] = sm_z[lt];
    bool row = t < M;
    real g[M], sl[M], carry[M];
    real rl = 0;
#pragma unroll
    for (int r = 0; r < M; ++r) {
        g[r] = 0;
        sl[r] = 0;
        carry[r] = 0;
        if (row) D[t][r] = 0;
    }
    if (row && has_left) {
#pragma unroll
        for (int r = 0; r < M; ++r) g[r] = lower_entry(p, a, b, first - 1, r, t);
    }
    for (int i = first; i < last; ++i) {
        long blk = (long)b * a.blocks + i;
        if (row)
            for (int r = 0; r <= t; ++r) D[t][r] += diag_entry(p, a, b, i, t, r);
        if (t == M) {
#pragma unroll
            for (int r = 0; r < M; ++r) carry[r] += (real)(rhs_scale * rhs[blk * M + r]);
        }
        __syncwarp(mask);
        for (int c = 0; c < M; ++c) {
            real dcc = D[c][c];
            if (!(dcc > 0) && t == 0) report_pivot(st, b, (i + 1) * sg.origin_scale - 1, c, (double)dcc);
            real piv = sqrt(dcc);
            __syncwarp(mask);
            if (row && t > c) D[t][c] /= piv;
            if (t == c) D[c][c] = piv;
            __syncwarp(mask);
            if (row && t > c) {
                real ltc = D[t][c];
                for (int r = c + 1; r <= t; ++r) D[t][r] -= ltc * D[r][c];
            }
            __syncwarp(mask);
        }
        if (row)
            for (int c = 0; c <= t; ++c) sg.c[blk * MP + t * (t + 1) / 2 + c] = D[t][c];
        bool next = i + 1 < a.blocks;
        real w[M];
#pragma unroll
        for (int r = 0; r < M; ++r) w[r] = row ? (next ? lower_entry(p, a, b, i, t, r) : (real)0) : carry[r];
#pragma unroll
        for (int c = 0; c < M; ++c) {
            real v = w[c];
#pragma unroll
            for (int r = 0; r < c; ++r) v -= D[c][r] * w[r];
            w[c] = v / D[c][c];
        }
        if (has_left) {
#pragma unroll
            for (int c = 0; c < M; ++c) {
                real v = g[c];
#pragma unroll
                for (int r = 0; r < c; ++r) v -= D[c][r] * g[r];
                g[c] = v / D[c][c];
            }
        }
        if (t <= M) {
#pragma unroll
            for (int r = 0; r < M; ++r) W[t][r] = w[r];
        }
        if (row && has_left) {
#pragma unroll
            for (int r = 0; r < M; ++r) Z[t][r] = g[r];
        }
        __syncwarp(mask);
        if (row) {
#pragma unroll
            for (int r = 0; r < M; ++r) {
                if (r > t) continue;
                real acc = 0;
#pragma unroll
                for (int c = 0; c < M; ++c) acc += w[c] * W[r][c];
                D[t][r] = -acc;
            }
            if (has_left) {
                real gn[M];
#pragma unroll
                for (int r = 0; r < M; ++r) {
                    real acc = 0, zz = 0;
#pragma unroll
                    for (int c = 0; c < M; ++c) {
                        acc += g[c] * W[r][c];
                        zz += g[c] * Z[r][c];
                    }
                    gn[r] = -acc;
                    if (r <= t) sl[r] -= zz;
                }
                real zy = 0;
#pragma unroll
                for (int c = 0; c < M; ++c) zy += g[c] * W[M][c];
                rl -= zy;
#pragma unroll
                for (int r = 0; r < M; ++r) g[r] = gn[r];
            }
        } else if (t == M) {
#pragma unroll
            for (int r = 0; r < M; ++r) {
                real acc = 0;
#pragma unroll
                for (int c = 0; c < M; ++c) acc += w[c] * W[r][c];
                carry[r] = -acc;
            }
        }
        __syncwarp(mask);
    }
    long s = (long)b * sg.count + seg;
    if (has_right) {
        if (row)
            for (int r = 0; r <= t; ++r) sg.sr[s * M * M + r * M + t] = D[t][r] + diag_entry(p, a, b, last, t, r);
        if (t == M) {
#pragma unroll
            for (int r = 0; r < M; ++r)
                sg.rr[s * M + r] = carry[r] + rhs_scale * rhs[((long)b * a.blocks + last) * M + r];
        }
        if (row && has_left) {
#pragma unroll
            for (int u = 0; u < M; ++u) sg.sc[s * M * M + t * M + u] = g[u];
        }
    }
    if (has_left && row) {
#pragma unroll
        for (int r = 0; r < M; ++r)
            if (r <= t) sg.sl[s * M * M + r * M + t] = sl[r];
        sg.rl[s * M + t] = rl;
    }
}

// The reduced system on the separators (block tridiagonal, SPD: a Schur
// complement), written as the next level's explicit band.
extern "C" __global__ void combine(LmState st, int iteration, int batch, Segments sg, real* ed, real* el,
                                   double* rhs_next) {
    if (finished(st, iteration)) return;
    long seps = sg.count - 1;
    long tid = (long)blockIdx.x * blockDim.x + threadIdx.x;
    if (tid >= batch * seps * M * M) return;
    int b = (int)(tid / (seps * M * M));
    long rem = tid % (seps * M * M);
    long j = rem / (M * M);
    int e = (int)(rem % (M * M));
    int col = e / M, r = e % M;
    int lo = min(col, r), hi = max(col, r);
    long s0 = (long)b * sg.count + j;
    long out = ((long)b * seps + j) * M * M;
    ed[out + e] = sg.sr[s0 * M * M + lo * M + hi] + sg.sl[(s0 + 1) * M * M + lo * M + hi];
    el[out + e] = j + 1 < seps ? sg.sc[(s0 + 1) * M * M + e] : (real)0;
    if (e < M) rhs_next[((long)b * seps + j) * M + e] = sg.rr[s0 * M + e] + sg.rl[(s0 + 1) * M + e];
}

// Triangular solves with one factor block held as rows (crow) and columns
// (ccol) across the team; v is this thread's entry.
__device__ inline real forward_team(unsigned mask, int t, const real* crow, real v) {
    real out = 0;
#pragma unroll
    for (int c = 0; c < M; ++c) {
        real yc = __shfl_sync(mask, v / crow[c], c, TEAM);
        if (t == c) out = yc;
        if (t > c) v -= crow[c] * yc;
    }
    return out;
}

__device__ inline real backward_team(unsigned mask, int t, const real* ccol, real v) {
    real out = 0;
#pragma unroll
    for (int c = M - 1; c >= 0; --c) {
        real xc = __shfl_sync(mask, v / ccol[c], c, TEAM);
        if (t == c) out = xc;
        if (t < c) v -= ccol[c] * xc;
    }
    return out;
}

__device__ inline void load_factor(const real* c, long blk, int t, real* crow, real* ccol) {
#pragma unroll
    for (int k = 0; k < M; ++k) {
        crow[k] = (t < M && k <= t) ? c[blk * MP + t * (t + 1) / 2 + k] : (real)0;
        ccol[k] = (t < M && k >= t) ? c[blk * MP + k * (k + 1) / 2 + t] : (real)0;
    }
}

// One team per segment: solves its interior with the separators' values
// (from the reduced solve, `xs`) moved to the right-hand side, and copies
// the separator values into x. Level-0 rhs is -g (rhs_scale = -1).
extern "C" __global__ void __launch_bounds__(TPB)
    solve_segments(Params p, LmState st, int iteration, Band a, Segments sg, const double* rhs, double rhs_scale,
                   const double* xs, double* x) {
    if (finished(st, iteration)) return;
    int lt = threadIdx.x / TEAM, t = threadIdx.x % TEAM;
    long team = (long)blockIdx.x * TEAMS + lt;
    if (team >= (long)a.batch * sg.count) return;
    unsigned mask = team_mask();
    int b = (int)(team / sg.count), seg = (int)(team % sg.count);
    int first = seg * sg.length;
    int end = min(first + sg.length, a.blocks);
    bool has_right = seg + 1 < sg.count, has_left = seg > 0;
    int last = has_right ? end - 1 : end;
    bool row = t < M;
    long seps = sg.count - 1;
    real crow[M], ccol[M];
    real carry = 0;
    for (int i = first; i < last; ++i) {
        long blk = (long)b * a.blocks + i;
        load_factor(sg.c, blk, t, crow, ccol);
        real v = row ? (real)(rhs_scale * rhs[blk * M + t]) - carry : (real)0;
        if (row && i == first && has_left) {
            const double* xl = xs + ((long)b * seps + seg - 1) * M;
            for (int c = 0; c < M; ++c) v -= lower_entry(p, a, b, first - 1, t, c) * (real)xl[c];
        }
        if (row && i == last - 1 && has_right) {
            const double* xr = xs + ((long)b * seps + seg) * M;
            for (int c = 0; c < M; ++c) v -= lower_entry(p, a, b, i, c, t) * (real)xr[c];
        }
        real y = forward_team(mask, t, crow, v);
        if (row) x[blk * M + t] = y;
        if (i + 1 < last) {
            real z = backward_team(mask, t, ccol, y);
            carry = 0;
#pragma unroll
            for (int u = 0; u < M; ++u) {
                real zu = __shfl_sync(mask, z, u, TEAM);
                if (row) carry += lower_entry(p, a, b, i, t, u) * zu;
            }
        }
    }
    real xnext = 0;
    for (int i = last - 1; i >= first; --i) {
        long blk = (long)b * a.blocks + i;
        load_factor(sg.c, blk, t, crow, ccol);
        real v = row ? (real)x[blk * M + t] : (real)0;
        if (i < last - 1) {
            real u = 0;
#pragma unroll
            for (int r = 0; r < M; ++r) {
                real xr = __shfl_sync(mask, xnext, r, TEAM);
                if (row) u += lower_entry(p, a, b, i, r, t) * xr;
            }
            v -= forward_team(mask, t, crow, u);
        }
        xnext = backward_team(mask, t, ccol, v);
        if (row) x[blk * M + t] = xnext;
    }
    if (has_right && row) x[((long)b * a.blocks + last) * M + t] = xs[((long)b * seps + seg) * M + t];
}

// ---- pcg: block-Jacobi preconditioned CG with device-side termination ----

struct Cg {
    real* pc;        // per-frame Cholesky factor of the damped diagonal block, NP each
    double* r;
    double* z;
    double* dir;
    double* ad;      // A dir
    double* partial;  // 2 per thread block
    double* rz;       // per trajectory
    double* alpha;
    double* target;
    int* active;
    int* iterations;  // CG iterations summed over the solve, per trajectory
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

// y = A x on unknown `k` (row t of block i) of trajectory b.
__device__ inline double band_row(const Params& p, const Band& a, int b, int i, int t, const double* x) {
    const double* xb = x + (long)b * a.blocks * M;
    double v = 0;
    for (int u = 0; u < M; ++u) v += diag_entry(p, a, b, i, t, u) * xb[(long)i * M + u];
    if (i > 0)
        for (int u = 0; u < M; ++u) v += lower_entry(p, a, b, i - 1, t, u) * xb[(long)(i - 1) * M + u];
    if (i + 1 < a.blocks)
        for (int u = 0; u < M; ++u) v += lower_entry(p, a, b, i, u, t) * xb[(long)(i + 1) * M + u];
    return v;
}

// z = P^-1 r for one frame (NDOF unknowns starting at `o`).
__device__ inline void precondition_frame(const real* pc, long frame, const double* r, double* z, long o) {
    const real* l = pc + frame * NP;
    double y[NDOF];
    for (int i = 0; i < NDOF; ++i) {
        double v = r[o + i];
        for (int k = 0; k < i; ++k) v -= l[i * (i + 1) / 2 + k] * y[k];
        y[i] = v / l[i * (i + 1) / 2 + i];
    }
    for (int i = NDOF - 1; i >= 0; --i) {
        double v = y[i];
        for (int k = i + 1; k < NDOF; ++k) v -= l[k * (k + 1) / 2 + i] * y[k];
        y[i] = v / l[i * (i + 1) / 2 + i];
    }
    for (int i = 0; i < NDOF; ++i) z[o + i] = y[i];
}

// Grid: x over padded frames of a trajectory, y over trajectories. Factors
// the preconditioner, forms r = rhs - A x (x warm from the last solve),
// z = P^-1 r, dir = z; partials of r.z and r.r.
extern "C" __global__ void cg_start(Params p, LmState st, int iteration, Band a, Cg cg, const double* rhs,
                                    double rhs_scale, const double* x) {
    if (finished(st, iteration)) return;
    int b = blockIdx.y;
    int f = blockIdx.x * blockDim.x + threadIdx.x;
    double rz = 0, rr = 0;
    if (f < a.blocks * KFR) {
        int i = f / KFR, k = f % KFR;
        long frame = (long)b * a.blocks * KFR + f;
        real* l = cg.pc + frame * NP;
        for (int c = 0; c < NDOF; ++c) {
            for (int r = c; r < NDOF; ++r) {
                double v = diag_entry(p, a, b, i, k * NDOF + r, k * NDOF + c);
                for (int q = 0; q < c; ++q) v -= (double)l[r * (r + 1) / 2 + q] * l[c * (c + 1) / 2 + q];
                if (r == c) {
                    if (!(v > 0) && atomicCAS(st.error, 0, 1) == 0) {
                        st.error[1] = b;
                        st.error[2] = f;
                        st.error[3] = c;
                        *st.error_pivot = v;
                    }
                    l[c * (c + 1) / 2 + c] = (real)sqrt(v);
                } else {
                    l[r * (r + 1) / 2 + c] = (real)(v / l[c * (c + 1) / 2 + c]);
                }
            }
        }
        long o = (long)b * a.blocks * M + (long)f * NDOF;
        for (int j = 0; j < NDOF; ++j)
            cg.r[o + j] = rhs_scale * rhs[o + j] - band_row(p, a, b, i, k * NDOF + j, x);
        precondition_frame(cg.pc, frame, cg.r, cg.z, o);
        for (int j = 0; j < NDOF; ++j) {
            cg.dir[o + j] = cg.z[o + j];
            rz += cg.r[o + j] * cg.z[o + j];
            rr += cg.r[o + j] * cg.r[o + j];
        }
    }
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

// x += alpha dir, r -= alpha ad, z = P^-1 r; partials of r.z and r.r.
extern "C" __global__ void cg_update(LmState st, int iteration, Band a, Cg cg, double* x) {
    if (finished(st, iteration)) return;
    int b = blockIdx.y;
    if (!cg.active[b]) return;
    int f = blockIdx.x * blockDim.x + threadIdx.x;
    double rz = 0, rr = 0;
    if (f < a.blocks * KFR) {
        double alpha = cg.alpha[b];
        long o = (long)b * a.blocks * M + (long)f * NDOF;
        for (int j = 0; j < NDOF; ++j) {
            x[o + j] += alpha * cg.dir[o + j];
            cg.r[o + j] -= alpha * cg.ad[o + j];
        }
        precondition_frame(cg.pc, (long)b * a.blocks * KFR + f, cg.r, cg.z, o);
        for (int j = 0; j < NDOF; ++j) {
            rz += cg.r[o + j] * cg.z[o + j];
            rr += cg.r[o + j] * cg.r[o + j];
        }
    }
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
