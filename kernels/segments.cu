// direct and spike on the device: one team per segment of a trajectory's
// superblock chain, rows of each block across the team. The host defines
// TPB, the threads per thread block (a multiple of TEAM sized so the
// teams' shared memory fits the 48 KB static limit), and the segment walks'
// launch bounds (FACTOR_BOUNDS, SOLVE_BOUNDS).

#define TEAMS (TPB / TEAM)

// A segment partition of every trajectory's chain: segment p holds blocks
// [p L, min((p + 1) L, blocks)); all but the last end in a separator.
struct Segments {
    int length, count;
    long origin_scale;  // block j of this level is level-0 block (j + 1) scale - 1
    real* c;            // Cholesky factor of each interior block, lower-packed, diagonal inverted
    real* sr;           // D_sep - W W^T of the right separator (lower)
    real* sl;           // -sum Z Z^T onto the left separator (lower)
    real* sc;           // S(right separator, left separator)
    double* rr;
    double* rl;
    // A chain level (one segment; or direct's two teams, walking towards the
    // middle block): per block G_i = D_i^-1 R_i^T (column t at gt[t M ..])
    // and u_i = D_i^-1 b_i, D_i and b_i after elimination and R_i the
    // coupling to the next block walked (L_i, or L_{i-1}^T walking down), so
    // that its solve is the walk x_i = u_i - G_i x_next. Null on spike's
    // levels with separators.
    real* gt;
    double* u;
};

// One team's place: trajectory b, segment seg, interior blocks
// [first, last), a right separator at `last` unless it is the chain's end.
struct Team {
    int lt, t, b, seg, first, last;
    bool has_left, has_right, row;
    unsigned mask;
};

__device__ inline bool team_of(const Band& a, const Segments& sg, Team& tm) {
    tm.lt = threadIdx.x / TEAM;
    tm.t = threadIdx.x % TEAM;
    long team = (long)blockIdx.x * TEAMS + tm.lt;
    if (team >= (long)a.batch * sg.count) return false;
    tm.mask = team_mask();
    tm.b = (int)(team / sg.count);
    tm.seg = (int)(team % sg.count);
    tm.first = tm.seg * sg.length;
    int end = min(tm.first + sg.length, a.blocks);
    tm.has_right = tm.seg + 1 < sg.count;
    tm.has_left = tm.seg > 0;
    tm.last = tm.has_right ? end - 1 : end;
    tm.row = tm.t < M;
    return true;
}

// ---- Staging. The serial walk along a segment is latency-bound, so each
// block's inputs are fetched one block ahead: independent coalesced loads
// into registers, consumed (stored to the team's shared stage) only after
// the current block's arithmetic.

#define STAGE_HF (KFR * NP)             // per-frame blocks of the block's frames
#define STAGE_V ((KFR + 1) * NDOF)      // velocity steps of frames f0 - 1 .. f0 + KFR - 1
#define STAGE_D (STAGE_HF + STAGE_V + M)  // and the block's right-hand side
#define FETCH_D ((STAGE_D + TEAM - 1) / TEAM)
#define FETCH_C ((MP + TEAM - 1) / TEAM)
#define FETCH_F ((3 * KFR + TEAM - 1) / TEAM)

// The thread block's copy of the stencil constants (file scope, so that
// reads through the stage are known to be shared-memory reads).
__shared__ Stencils block_stencils;

// Block i's inputs; read by diag_entry / lower_entry like GlobalFrames
// (for L_{i-1} and L_i as well as D_i). FACTOR: with the block's factor.
template <bool FACTOR>
struct Stage {
    double v[STAGE_D];
    real c[FACTOR ? MP : 1];
    unsigned char free_[3 * KFR];  // frames f0 - KFR .. f0 + 2 KFR - 1
    int f0;
    __device__ double hf(int f, int e) const { return v[(f - f0) * NP + e]; }
    __device__ double vstep(int f, int j) const { return v[STAGE_HF + (f - f0 + 1) * NDOF + j]; }
    __device__ bool free(int f) const { return free_[f - f0 + KFR]; }
    __device__ const Stencils& stencils() const { return block_stencils; }
    __device__ double rhs(int r) const { return v[STAGE_HF + STAGE_V + r]; }
};

struct Fetch {
    double v[FETCH_D];
    real c[FETCH_C];
    unsigned char pinned[FETCH_F];  // 1 also for frames outside the trajectory
};

// Issues block i's loads: per-frame blocks (HF, composed band only),
// velocity steps and pin flags (composed band), rhs_scale * rhs (when
// given) and the factor (FACTOR).
template <bool HF, bool FACTOR>
__device__ inline void fetch(const Params& p, const Band& a, const Segments& sg, int b, int i, const double* rhs,
                             double rhs_scale, int t, Fetch& f) {
    long index = (long)b * p.frames;
    long blk = (long)b * a.blocks + i;
    int f0 = i * KFR;
    bool composed = !a.ed;
#pragma unroll
    for (int k = 0; k < FETCH_D; ++k) {
        int e = k * TEAM + t;
        double v = 0.0;
        if (e < STAGE_HF) {
            if (HF && composed && f0 + e / NP < p.frames) v = a.hf[(index + f0) * NP + e];
        } else if (e < STAGE_HF + STAGE_V) {
            int o = e - STAGE_HF, fr = f0 - 1 + o / NDOF;
            if (composed && fr >= 0 && fr < p.frames) v = a.vstep[(index + f0 - 1) * NDOF + o];
        } else if (e < STAGE_D && rhs) {
            v = rhs_scale * rhs[blk * M + e - STAGE_HF - STAGE_V];
        }
        f.v[k] = v;
    }
    if (FACTOR) {
#pragma unroll
        for (int k = 0; k < FETCH_C; ++k) {
            int e = k * TEAM + t;
            f.c[k] = e < MP ? sg.c[blk * MP + e] : (real)0;
        }
    }
#pragma unroll
    for (int k = 0; k < FETCH_F; ++k) {
        int e = k * TEAM + t, fr = f0 - KFR + e;
        f.pinned[k] = composed && e < 3 * KFR && fr >= 0 && fr < p.frames ? p.pinned[fr] : (unsigned char)1;
    }
}

template <bool FACTOR>
__device__ inline void stage_store(Stage<FACTOR>& s, const Fetch& f, int i, int t) {
#pragma unroll
    for (int k = 0; k < FETCH_D; ++k) {
        int e = k * TEAM + t;
        if (e < STAGE_D) s.v[e] = f.v[k];
    }
    if (FACTOR) {
#pragma unroll
        for (int k = 0; k < FETCH_C; ++k) {
            int e = k * TEAM + t;
            if (e < MP) s.c[e] = f.c[k];
        }
    }
#pragma unroll
    for (int k = 0; k < FETCH_F; ++k) {
        int e = k * TEAM + t;
        if (e < 3 * KFR) s.free_[e] = !f.pinned[k];
    }
    if (t == 0) s.f0 = i * KFR;
}

// f(u) for u < M where each call reads one band entry: unrolled for an
// explicit band (its loads go out together), rolled for a composed one
// (unrolled, each call inlines its stencil sums and the code outgrows the
// instruction cache).
template <class F>
__device__ inline void each_entry(const Band& a, F f) {
    if (a.el) {
#pragma unroll
        for (int u = 0; u < M; ++u) f(u);
    } else {
#pragma unroll 1
        for (int u = 0; u < M; ++u) f(u);
    }
}

// Row t of D_i added into `row` (entries r <= t), and row t of L_i into
// `out`. An explicit band's loads are issued together (unrolled).
template <class Frames>
__device__ inline void add_d_row(const Params& p, const Band& a, const Frames& d, int b, int i, int t, real* row) {
    if (a.ed) {
#pragma unroll
        for (int r = 0; r < M; ++r)
            if (r <= t) row[r] += diag_entry(p, a, d, b, i, t, r);
    } else {
        composed_d_row(a, d, b, i, t, row);
    }
}

// Row t of L_i into `out`, or with COLUMN its column t (row t of L_i^T:
// the coupling of block i's row t to block i + 1, for a walk down the chain).
template <bool COLUMN, class Frames>
__device__ inline void l_line(const Params& p, const Band& a, const Frames& d, int b, int i, int t, real* out) {
    if (a.el) {
#pragma unroll
        for (int u = 0; u < M; ++u) out[u] = COLUMN ? lower_entry(p, a, d, b, i, u, t) : lower_entry(p, a, d, b, i, t, u);
    } else if (COLUMN) {
        composed_l_col(d, i, t, out);
    } else {
        composed_l_row(d, i, t, out);
    }
}

// x C^T = x for the team's rows x = w (and z with SPIKE) in registers, C
// the block's factor (its strict lower part transposed into D's strict
// upper triangle, so that column c is row c's tail, read in pairs; the
// inverted diagonal in inv), column by column (short dependency chains).
template <bool SPIKE>
__device__ inline void column_solve(const real (*D)[M + 1], const real (&inv)[M], real (&w)[M], real (&z)[M]) {
#pragma unroll
    for (int c = 0; c < M; ++c) {
        w[c] *= inv[c];
        if (SPIKE) z[c] *= inv[c];
#pragma unroll
        for (int r0 = (c + 1) & ~1; r0 < M; r0 += 2) {
            real_pair d = pair_at(D[c], r0);
            if (r0 > c) {
                w[r0] -= d.x * w[c];
                if (SPIKE) z[r0] -= d.x * z[c];
            }
            if (r0 + 1 < M) {
                w[r0 + 1] -= d.y * w[c];
                if (SPIKE) z[r0 + 1] -= d.y * z[c];
            }
        }
    }
}

// One team per segment: block Cholesky of the interior (its factor kept for
// the solve) and elimination of the interior onto its two separators. Row t
// of each block belongs to thread t; thread M carries the right-hand side
// as an extra row, so y = C^-1 b is the same triangular solve as W = L C^-T.
// A chain level (direct, spike's last level) has no spike rows and keeps G
// and u (CHAIN); `reverse` walks its segment from the end down onto its
// left separator (the second team of a twisted level).
template <bool CHAIN>
__device__ inline void factor_walk(const Params& p, const LmState& st, const Band& a, const Segments& sg,
                                   const double* rhs, double rhs_scale, const Team& tm, Stage<false>& S,
                                   real (*D)[M + 1], real (*W)[M + 1], real (*SL)[M + 1], real (*Z)[M + 1],
                                   double* carry, bool reverse) {
    const int t = tm.t, b = tm.b;
    const bool row = tm.row, has_left = !CHAIN && tm.has_left;
    const int start = reverse ? tm.last - 1 : tm.first, step = reverse ? -1 : 1;
    real rl = 0;
#pragma unroll
    for (int r = 0; r < M; ++r) {
        if (row) {
            D[t][r] = 0;
            SL[t][r] = 0;
        }
    }
    if (row) carry[t] = 0;
    Fetch f;
    fetch<true, false>(p, a, sg, b, start, rhs, rhs_scale, t, f);
    stage_store<false>(S, f, start, t);
    __syncwarp(tm.mask);
    // Row t of the left separator's spike through the interior, in registers
    // (in Z only while the team forms Z Z^T).
    real z[M];
    if (row) {
        // Column t of L_{first-1}.
        each_entry(a, [&](int r) { W[t][r] = has_left ? lower_entry(p, a, S, b, tm.first - 1, r, t) : (real)0; });
    }
#pragma unroll
    for (int r = 0; r < M; ++r) z[r] = row ? W[t][r] : (real)0;
    for (int i = start; i >= tm.first && i < tm.last; i += step) {
        long blk = (long)b * a.blocks + i;
        // The next block walked (or the separator): i + 1, or i - 1 in reverse.
        bool next = reverse || i + 1 < a.blocks;
        if (next) fetch<true, false>(p, a, sg, b, i + step, rhs, rhs_scale, t, f);
        if (row) {
            add_d_row(p, a, S, b, i, t, D[t]);
            carry[t] += S.rhs(t);
            // Row t of the coupling to the next block (L_i, or L_{i-1}^T in
            // reverse), in W[t] until this block's W replaces it.
            if (reverse) {
                l_line<true>(p, a, S, b, i - 1, t, W[t]);
            } else if (next) {
                l_line<false>(p, a, S, b, i, t, W[t]);
            } else {
                for (int r = 0; r < M; ++r) W[t][r] = 0;
            }
        }
        __syncwarp(tm.mask);
        // The block's Cholesky factor, row t in registers.
        real d[M];
#pragma unroll
        for (int r = 0; r < M; ++r) d[r] = row ? D[t][r] : (real)0;
        real inv[M], own_inv, bad_pivot;
        int bad = team_cholesky(tm.mask, t, d, inv, own_inv, bad_pivot);
        if (t == 0 && bad >= 0) report_pivot(st, b, (i + 1) * sg.origin_scale - 1, bad, (double)bad_pivot);
        if (row) {
#pragma unroll
            for (int c = 0; c < M; ++c) {
                if (c < t) D[c][t] = d[c];
                // A copy of the factor for G and u, which come after D holds the Schur term.
                if (CHAIN && c <= t) Z[t][c] = c == t ? own_inv : d[c];
            }
            D[t][t] = own_inv;
        }
        __syncwarp(tm.mask);
        // The factor, lower-packed, from D: consecutive entries by consecutive
        // threads (coalesced; row by row it would scatter each store).
#pragma unroll
        for (int k = 0; k < FETCH_C; ++k) {
            int e = k * TEAM + t;
            if (e < MP) {
                int r = (int)((sqrtf(8.0f * e + 1.0f) - 1.0f) * 0.5f);
                r += (r + 1) * (r + 2) / 2 <= e;
                int c = e - r * (r + 1) / 2;
                sg.c[blk * MP + e] = c == r ? D[r][r] : D[c][r];
            }
        }
        // w C^T = (row t of L_i, or the carried rhs for thread M), and the
        // spike's row likewise where there is a left separator.
        real w[M];
#pragma unroll
        for (int r = 0; r < M; ++r) w[r] = row ? W[t][r] : (t == M ? (real)carry[r] : (real)0);
        if (has_left)
            column_solve<true>(D, inv, w, z);
        else
            column_solve<false>(D, inv, w, z);
        if (t <= M) {
#pragma unroll
            for (int r = 0; r < M; ++r) W[t][r] = w[r];
        }
        if (row && has_left) {
#pragma unroll
            for (int r = 0; r < M; ++r) Z[t][r] = z[r];
        }
        __syncwarp(tm.mask);
        // Block i's stage has been read for the last time.
        if (next) stage_store<false>(S, f, i + step, t);
        // -Z Z^T onto the left separator. All dots are formed (the team runs
        // the longest row's anyway) and the stores predicated, so the loops
        // do not branch.
        if (row && has_left) {
#pragma unroll
            for (int r = 0; r < M; ++r) {
                real zz = dot(z, Z[r]);
                if (r <= t) SL[t][r] -= zz;
            }
        }
        // One pass over W's rows: the next block's Schur term (rows) and
        // eliminated rhs (thread M), -w W^T, and the spike's move, Z <- -Z W^T
        // with -z . W[M] onto the left separator's rhs (z is 0 without a
        // left separator and on thread M).
        if (t <= M) {
            real zn[M];
#pragma unroll
            for (int r = 0; r <= M; ++r) {
                real wy, zy;
                dot_both(w, z, W[r], wy, zy);
                if (r == M) {
                    rl -= zy;
                } else {
                    zn[r] = -zy;
                    if (row && r <= t) D[t][r] = -wy;
                    if (!row) carry[r] = -wy;
                }
            }
            if (has_left) {
#pragma unroll
                for (int r = 0; r < M; ++r) z[r] = zn[r];
            }
        }
        if (CHAIN) {
            // g C = w (row vectors, w's last use), last column first: g^T = C^-T C^-1 (row t of
            // L_i)^T is column t of G_i; for the rhs row (thread M), u_i.
#pragma unroll
            for (int c = M - 1; c >= 0; --c) {
                w[c] *= Z[c][c];
#pragma unroll
                for (int r = 0; r < c; ++r) w[r] -= w[c] * Z[c][r];
            }
            if (row) {
#pragma unroll
                for (int c = 0; c < M; ++c) sg.gt[blk * M * M + t * M + c] = w[c];
            } else if (t == M) {
#pragma unroll
                for (int c = 0; c < M; ++c) sg.u[blk * M + c] = w[c];
            }
        }
        __syncwarp(tm.mask);
    }
    long s = (long)b * sg.count + tm.seg;
    if (tm.has_right && row) {
        // The stage now holds the separator block `last`.
        add_d_row(p, a, S, b, tm.last, t, D[t]);
        for (int r = 0; r <= t; ++r) sg.sr[s * M * M + r * M + t] = D[t][r];
        sg.rr[s * M + t] = carry[t] + S.rhs(t);
        if (has_left) {
#pragma unroll
            for (int u = 0; u < M; ++u) sg.sc[s * M * M + t * M + u] = z[u];
        }
    }
    if (has_left && row) {
        for (int r = 0; r <= t; ++r) sg.sl[s * M * M + r * M + t] = SL[t][r];
        sg.rl[s * M + t] = rl;
    }
    if (reverse && row) {
        // The left separator's share: the last Schur term and eliminated rhs.
        for (int r = 0; r <= t; ++r) sg.sl[s * M * M + r * M + t] = D[t][r];
        sg.rl[s * M + t] = carry[t];
    }
}

// A level's factorization: spike's levels with separators (CHAIN false),
// or a chain level: one segment per trajectory (direct on short chains,
// spike's last level), or two walking towards their separator, the middle
// block (direct: block Thomas from both ends, the twisted factorization).
// One kernel each: one holding both walks needs far more registers.
template <bool CHAIN>
__device__ inline void factor_level(const Params& p, const LmState& st, int iteration, const Band& a,
                                    const Segments& sg, const double* rhs, double rhs_scale) {
    if (finished(st, iteration)) return;
    __shared__ Stage<false> sm_stage[TEAMS];
    // Rows of M + 1 entries, 16-byte aligned for pair_at.
    __shared__ __align__(16) real sm_d[TEAMS][M][M + 1];      // the block, its factor, then the next block's Schur term
    __shared__ __align__(16) real sm_w[TEAMS][M + 1][M + 1];  // rows of L C^-T, and C^-1 b as row M
    __shared__ __align__(16) real sm_z[TEAMS][M][M + 1];      // the spike's rows (chain: the factor's copy)
    __shared__ __align__(16) real sm_sl[TEAMS][M][M + 1];     // -sum Z Z^T onto the left separator
    __shared__ double sm_carry[TEAMS][M];       // the eliminated right-hand side of the next block
    load_stencils(p, block_stencils);
    __syncthreads();
    Team tm;
    if (!team_of(a, sg, tm)) return;
    factor_walk<CHAIN>(p, st, a, sg, rhs, rhs_scale, tm, sm_stage[tm.lt], sm_d[tm.lt], sm_w[tm.lt], sm_sl[tm.lt],
                       sm_z[tm.lt], sm_carry[tm.lt], CHAIN && tm.seg == 1);
}

extern "C" __global__ void FACTOR_BOUNDS
    factor_segments(Params p, LmState st, int iteration, Band a, Segments sg, const double* rhs, double rhs_scale) {
    factor_level<false>(p, st, iteration, a, sg, rhs, rhs_scale);
}

extern "C" __global__ void __launch_bounds__(TPB)
    factor_chain(Params p, LmState st, int iteration, Band a, Segments sg, const double* rhs, double rhs_scale) {
    factor_level<true>(p, st, iteration, a, sg, rhs, rhs_scale);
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

// Triangular solves with one factor block (inverted diagonal) held as rows
// (crow) and columns (ccol) across the team; v is this thread's entry.
__device__ inline real forward_team(unsigned mask, int t, const real* crow, real v) {
    real out = 0;
#pragma unroll
    for (int c = 0; c < M; ++c) {
        real yc = __shfl_sync(mask, v * crow[c], c, TEAM);
        if (t == c) out = yc;
        if (t > c) v -= crow[c] * yc;
    }
    return out;
}

__device__ inline real backward_team(unsigned mask, int t, const real* ccol, real v) {
    real out = 0;
#pragma unroll
    for (int c = M - 1; c >= 0; --c) {
        real xc = __shfl_sync(mask, v * ccol[c], c, TEAM);
        if (t == c) out = xc;
        if (t < c) v -= ccol[c] * xc;
    }
    return out;
}

__device__ inline void load_factor(const real* c, int t, real* crow, real* ccol) {
#pragma unroll
    for (int k = 0; k < M; ++k) {
        crow[k] = (t < M && k <= t) ? c[t * (t + 1) / 2 + k] : (real)0;
        ccol[k] = (t < M && k >= t) ? c[k * (k + 1) / 2 + t] : (real)0;
    }
}

// A chain level: x_i = u_i - G_i x_{i+1} from the last block back (the
// second team of a twisted level: x_i = u_i - G_i x_{i-1} up from the
// separator), the next block's G and u loaded while this block's product
// runs. xs: the separator's value (twisted levels), x: this level's answer.
extern "C" __global__ void __launch_bounds__(TPB)
    solve_chain(LmState st, int iteration, Band a, Segments sg, const double* xs, double* x) {
    if (finished(st, iteration)) return;
    __shared__ real sm_x[TEAMS][M];  // the last block's x, across the team
    Team tm;
    if (!team_of(a, sg, tm)) return;
    const int t = tm.t;
    const bool row = tm.row, up = tm.seg == 1;
    const int start = up ? tm.first : tm.last - 1, step = up ? 1 : -1;
    real* xn = sm_x[tm.lt];
    const long base = (long)tm.b * a.blocks;
    const double* sep = xs + (long)tm.b * (sg.count - 1) * M;
    real gn[M], un = 0;
    auto load = [&](int i) {
#pragma unroll
        for (int r = 0; r < M; ++r) gn[r] = row ? sg.gt[(base + i) * M * M + r * M + t] : (real)0;
        un = row ? (real)sg.u[(base + i) * M + t] : (real)0;
    };
    load(start);
    if (row) xn[t] = sg.count > 1 ? (real)sep[t] : (real)0;
    if (row && tm.has_right) x[(base + tm.last) * M + t] = sep[t];
    for (int i = start; i >= tm.first && i < tm.last; i += step) {
        real g[M], even = un, odd = 0;
#pragma unroll
        for (int r = 0; r < M; ++r) g[r] = gn[r];
        if (i + step >= tm.first && i + step < tm.last) load(i + step);
        __syncwarp(tm.mask);
#pragma unroll
        for (int r = 0; r < M; r += 2) {
            even -= g[r] * xn[r];
            if (r + 1 < M) odd -= g[r + 1] * xn[r + 1];
        }
        const real v = even + odd;
        __syncwarp(tm.mask);
        if (row) {
            xn[t] = v;
            x[(base + i) * M + t] = v;
        }
    }
}

// One team per segment: solves its interior with the separators' values
// (from the reduced solve, `xs`) moved to the right-hand side, and copies
// the separator values into x. Level-0 rhs is -g (rhs_scale = -1).
extern "C" __global__ void SOLVE_BOUNDS
    solve_segments(Params p, LmState st, int iteration, Band a, Segments sg, const double* rhs, double rhs_scale,
                   const double* xs, double* x) {
    if (finished(st, iteration)) return;
    __shared__ Stage<true> sm_stage[TEAMS];
    __shared__ real sm_l[TEAMS][M][M + 1];  // L_i of the current block, row t by thread t
    load_stencils(p, block_stencils);
    __syncthreads();
    Team tm;
    if (!team_of(a, sg, tm)) return;
    const int t = tm.t, b = tm.b, first = tm.first, last = tm.last;
    const bool row = tm.row;
    Stage<true>& S = sm_stage[tm.lt];
    real(*L)[M + 1] = sm_l[tm.lt];
    long seps = sg.count - 1;
    real crow[M], ccol[M];
    Fetch f;
    fetch<false, true>(p, a, sg, b, first, rhs, rhs_scale, t, f);
    stage_store<true>(S, f, first, t);
    __syncwarp(tm.mask);
    // Row t of L_i into L[t], visible to the team.
    auto build_l = [&](int i) {
        __syncwarp(tm.mask);
        if (row) l_line<false>(p, a, S, b, i, t, L[t]);
        __syncwarp(tm.mask);
    };
    real carry = 0;
    for (int i = first; i < last; ++i) {
        long blk = (long)b * a.blocks + i;
        bool next = i + 1 < last;
        if (next) fetch<false, true>(p, a, sg, b, i + 1, rhs, rhs_scale, t, f);
        build_l(i);
        load_factor(S.c, t, crow, ccol);
        real v = row ? (real)S.rhs(t) - carry : (real)0;
        if (row && i == first && tm.has_left) {
            const double* xl = xs + ((long)b * seps + tm.seg - 1) * M;
            each_entry(a, [&](int c) { v -= lower_entry(p, a, S, b, first - 1, t, c) * (real)xl[c]; });
        }
        if (row && i == last - 1 && tm.has_right) {
            const double* xr = xs + ((long)b * seps + tm.seg) * M;
            for (int c = 0; c < M; ++c) v -= L[c][t] * (real)xr[c];
        }
        real y = forward_team(tm.mask, t, crow, v);
        if (row) x[blk * M + t] = y;
        if (next) {
            real z = backward_team(tm.mask, t, ccol, y);
            carry = 0;
#pragma unroll
            for (int u = 0; u < M; ++u) {
                real zu = __shfl_sync(tm.mask, z, u, TEAM);
                if (row) carry += L[t][u] * zu;
            }
            __syncwarp(tm.mask);
            stage_store<true>(S, f, i + 1, t);
            __syncwarp(tm.mask);
        }
    }
    // The stage holds block last - 1; walk back.
    real xnext = 0;
    real xi_next = row ? (real)x[((long)b * a.blocks + last - 1) * M + t] : (real)0;
    for (int i = last - 1; i >= first; --i) {
        long blk = (long)b * a.blocks + i;
        bool next = i > first;
        real xi = xi_next;
        if (next) {
            fetch<false, true>(p, a, sg, b, i - 1, nullptr, 0.0, t, f);
            if (row) xi_next = (real)x[(blk - 1) * M + t];
        }
        load_factor(S.c, t, crow, ccol);
        real v = xi;
        if (i < last - 1) {
            build_l(i);
            real u = 0;
#pragma unroll
            for (int r = 0; r < M; ++r) {
                real xr = __shfl_sync(tm.mask, xnext, r, TEAM);
                if (row) u += L[r][t] * xr;
            }
            v -= forward_team(tm.mask, t, crow, u);
        }
        xnext = backward_team(tm.mask, t, ccol, v);
        if (row) x[blk * M + t] = xnext;
        if (next) {
            __syncwarp(tm.mask);
            stage_store<true>(S, f, i - 1, t);
            __syncwarp(tm.mask);
        }
    }
    if (tm.has_right && row) x[((long)b * a.blocks + last) * M + t] = xs[((long)b * seps + tm.seg) * M + t];
}
