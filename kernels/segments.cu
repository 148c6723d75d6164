// direct and spike on the device: one team per segment of a trajectory's
// superblock chain, rows of each block across the team.

#define TPB (TEAM <= 16 ? 128 : 64)
#define TEAMS (TPB / TEAM)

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

