// Shared definitions of the engrave device kernels. The host prepends the
// specialization: NDOF (joints), KFR (frames per superblock), TEAM (threads
// per segment team, a power of two > NDOF * KFR), REAL (the band's type),
// NSTENCIL (smoothing stencils, 0..3).

#define M (NDOF * KFR)
#define MP (M * (M + 1) / 2)
#define NP (NDOF * (NDOF + 1) / 2)
typedef REAL real;

struct Joint {
    double rot[9];  // row-major fixed rotation from the previous frame
    double trans[3];
    double axis[3];
    int revolute;
    int along_z;
};

// Everything that defines the objective, passed by value to every kernel.
struct Params {
    int batch, frames, blocks, dim;  // B, T, superblocks and unknowns per trajectory
    double dt;
    Joint joint[NDOF];
    double tip_rot[9], tip_trans[3];
    double limit_lo[NDOF], limit_hi[NDOF], rest[NDOF], vmax[NDOF];
    double w_limit, w_rest, w_vlim;
    int order[3];
    int pad;
    double coeff[3][4];     // stencil coefficients, already / dt^order
    double sw2[3][NDOF];    // stencil weight squared per joint
    const double* target_pos;   // B*T*3
    const double* target_axis;  // B*T*3
    const double* w_pos;        // B*T
    const double* w_axis;       // B*T
    const unsigned char* pinned;  // T
};

// The LM accept and damping rule, laid out exactly as LmRule in
// src/solve/lm.rs (which documents it), where its values live.
struct LmRule {
    double accept_ratio;    // accept a step whose gain ratio exceeds this
    double shrink_floor;    // accepted: lambda *= max(1 - (2 rho - 1)^3, shrink_floor)
    double growth_initial;  // rejected: lambda *= growth, growth *= growth_factor;
    double growth_factor;   // accepted: growth = growth_initial
    double lambda_min, lambda_max;
    double initial_damping;
    double tolerance;  // converged at this relative decrease of an accepted step; 0: never
};

// Per-iteration LM state on the device, one slot per trajectory.
struct LmState {
    double* cost;
    double* lambda;
    double* growth;
    int* converged;
    int* done;  // iteration count at which every trajectory converged (0: not yet)
    double* cost_trace;  // (iterations + 1) * B
    double* damping;     // iterations * B
    int* accepted;       // iterations * B
    int* error;          // [set, trajectory, frame, joint]
    double* error_pivot;
};

struct Tool {
    double pos[3], axis[3];
    double jp[3][NDOF], ja[3][NDOF];
};

__device__ inline void mat3_vec(const double* r, const double* v, double* out) {
    for (int i = 0; i < 3; ++i) out[i] = r[3 * i] * v[0] + r[3 * i + 1] * v[1] + r[3 * i + 2] * v[2];
}

__device__ inline void mat3_mul(double* r, const double* b) {
    double o[9];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) o[3 * i + j] = r[3 * i] * b[j] + r[3 * i + 1] * b[3 + j] + r[3 * i + 2] * b[6 + j];
    for (int i = 0; i < 9; ++i) r[i] = o[i];
}

__device__ inline void cross(const double* a, const double* b, double* o) {
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

// The same chain walk as the CPU's Kinematics::frames: translation, fixed
// rotation, then the joint motion. With `jac`, the Jacobians too.
__device__ void forward(const Params& p, const double* q, Tool& tool, bool jac) {
    double r[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    double pos[3] = {0, 0, 0};
    double axes[NDOF][3], origins[NDOF][3];
#pragma unroll
    for (int i = 0; i < NDOF; ++i) {
        const Joint& j = p.joint[i];
        double d[3];
        mat3_vec(r, j.trans, d);
        for (int c = 0; c < 3; ++c) pos[c] += d[c];
        mat3_mul(r, j.rot);
        for (int c = 0; c < 3; ++c) origins[i][c] = pos[c];
        mat3_vec(r, j.axis, axes[i]);
        if (j.revolute) {
            double s, co;
            sincos(q[i], &s, &co);
            if (j.along_z) {
                for (int c = 0; c < 3; ++c) {
                    double c0 = r[3 * c], c1 = r[3 * c + 1];
                    r[3 * c] = c0 * co + c1 * s;
                    r[3 * c + 1] = c1 * co - c0 * s;
                }
            } else {
                // Rodrigues: R(a, q) = I + sin q [a]x + (1 - cos q) [a]x^2
                const double* a = j.axis;
                double k[9] = {0, -a[2], a[1], a[2], 0, -a[0], -a[1], a[0], 0};
                double rot[9];
                for (int x = 0; x < 3; ++x)
                    for (int y = 0; y < 3; ++y) {
                        double k2 = k[3 * x] * k[y] + k[3 * x + 1] * k[3 + y] + k[3 * x + 2] * k[6 + y];
                        rot[3 * x + y] = (x == y ? 1.0 : 0.0) + s * k[3 * x + y] + (1.0 - co) * k2;
                    }
                mat3_mul(r, rot);
            }
        } else {
            for (int c = 0; c < 3; ++c) pos[c] += axes[i][c] * q[i];
        }
    }
    double d[3];
    mat3_vec(r, p.tip_trans, d);
    for (int c = 0; c < 3; ++c) pos[c] += d[c];
    mat3_mul(r, p.tip_rot);
    for (int c = 0; c < 3; ++c) {
        tool.pos[c] = pos[c];
        tool.axis[c] = r[3 * c + 2];
    }
    if (!jac) return;
#pragma unroll
    for (int i = 0; i < NDOF; ++i) {
        double lin[3], ang[3];
        if (p.joint[i].revolute) {
            double arm[3] = {pos[0] - origins[i][0], pos[1] - origins[i][1], pos[2] - origins[i][2]};
            cross(axes[i], arm, lin);
            cross(axes[i], tool.axis, ang);
        } else {
            for (int c = 0; c < 3; ++c) {
                lin[c] = axes[i][c];
                ang[c] = 0.0;
            }
        }
        for (int c = 0; c < 3; ++c) {
            tool.jp[c][i] = lin[c];
            tool.ja[c][i] = ang[c];
        }
    }
}

__device__ inline double limit_excess(const Params& p, int j, double v) {
    if (v > p.limit_hi[j]) return v - p.limit_hi[j];
    if (v < p.limit_lo[j]) return v - p.limit_lo[j];
    return 0.0;
}

// Per-frame cost (position, axis, limits, rest) of frame `index` at qt.
__device__ double frame_cost(const Params& p, long index, const double* qt) {
    Tool tool;
    forward(p, qt, tool, false);
    double wp = p.w_pos[index], wa = p.w_axis[index];
    double cost = 0.0;
    for (int c = 0; c < 3; ++c) {
        double ep = tool.pos[c] - p.target_pos[3 * index + c];
        double ea = tool.axis[c] - p.target_axis[3 * index + c];
        cost += wp * wp * ep * ep + wa * wa * ea * ea;
    }
    for (int j = 0; j < NDOF; ++j) {
        double e = limit_excess(p, j, qt[j]);
        cost += p.w_limit * p.w_limit * e * e;
        double d = qt[j] - p.rest[j];
        cost += p.w_rest * p.w_rest * d * d;
    }
    return 0.5 * cost;
}

// Per-frame Gauss-Newton block (lower-packed, NP) and gradient at qt.
__device__ void frame_system(const Params& p, long index, const double* qt, double* h, double* g) {
    Tool tool;
    forward(p, qt, tool, true);
    double wp2 = p.w_pos[index] * p.w_pos[index], wa2 = p.w_axis[index] * p.w_axis[index];
    double ep[3], ea[3];
    for (int c = 0; c < 3; ++c) {
        ep[c] = (tool.pos[c] - p.target_pos[3 * index + c]) * wp2;
        ea[c] = (tool.axis[c] - p.target_axis[3 * index + c]) * wa2;
    }
#pragma unroll
    for (int r = 0; r < NDOF; ++r) {
#pragma unroll
        for (int c = 0; c <= r; ++c) {
            double v = 0.0;
            for (int x = 0; x < 3; ++x) v += wp2 * tool.jp[x][r] * tool.jp[x][c] + wa2 * tool.ja[x][r] * tool.ja[x][c];
            h[r * (r + 1) / 2 + c] = v;
        }
        double v = 0.0;
        for (int x = 0; x < 3; ++x) v += tool.jp[x][r] * ep[x] + tool.ja[x][r] * ea[x];
        g[r] = v;
    }
    double wl2 = p.w_limit * p.w_limit, wr2 = p.w_rest * p.w_rest;
#pragma unroll
    for (int j = 0; j < NDOF; ++j) {
        double e = limit_excess(p, j, qt[j]);
        double* hjj = &h[j * (j + 1) / 2 + j];
        if (e != 0.0) {
            *hjj += wl2;
            g[j] += wl2 * e;
        }
        *hjj += wr2;
        g[j] += wr2 * (qt[j] - p.rest[j]);
    }
}

// Smoothing stencils' (constant) Hessian entry between frames fa and fb at
// joint j of a trajectory of `frames` frames; `p` is the Params or a Stencils copy.
template <class S>
__device__ inline double stencil_sum(const S& p, int frames, int fa, int fb, int j) {
    double v = 0.0;
    for (int st = 0; st < NSTENCIL; ++st) {
        int o = p.order[st];
        int lo = max(max(fa, fb) - o, 0), hi = min(fa, fb);
        for (int s = lo; s <= hi; ++s)
            if (s + o < frames) v += p.sw2[st][j] * p.coeff[st][fa - s] * p.coeff[st][fb - s];
    }
    return v;
}

__device__ inline double stencil_h(const Params& p, int fa, int fb, int j) {
    return stencil_sum(p, p.frames, fa, fb, j);
}

// The stencils' constants, for a copy in shared memory: read at
// thread-dependent indices, they serialize when read from the parameter bank.
// `interior[d][j]`: the entry (fa, fb) for fa = fb + d, both at least
// `reach` frames from either end (the same sum, so the same rounding).
struct Stencils {
    int order[3];
    int frames, reach;
    double coeff[3][4];
    double sw2[3][NDOF];
    double interior[4][NDOF];
};

__device__ inline void load_stencils(const Params& p, Stencils& s) {
    int reach = 0;
    for (int st = 0; st < NSTENCIL; ++st) reach = max(reach, p.order[st]);
    for (int e = threadIdx.x; e < 3 * 4 + 3 * NDOF + 4 * NDOF + 5; e += blockDim.x) {
        if (e < 12) {
            s.coeff[e / 4][e % 4] = p.coeff[e / 4][e % 4];
        } else if (e < 12 + 3 * NDOF) {
            s.sw2[(e - 12) / NDOF][(e - 12) % NDOF] = p.sw2[(e - 12) / NDOF][(e - 12) % NDOF];
        } else if (e < 12 + 7 * NDOF) {
            int k = e - 12 - 3 * NDOF;
            s.interior[k / NDOF][k % NDOF] = stencil_sum(p, 1 << 30, reach + k / NDOF, reach, k % NDOF);
        } else if (e < 15 + 7 * NDOF) {
            s.order[e - 12 - 7 * NDOF] = p.order[e - 12 - 7 * NDOF];
        } else if (e == 15 + 7 * NDOF) {
            s.frames = p.frames;
        } else {
            s.reach = reach;
        }
    }
}

__device__ inline double stencil_h(const Stencils& s, int fa, int fb, int j) {
    if (fa >= fb && fb >= s.reach && fa + s.reach < s.frames) return fa - fb <= s.reach ? s.interior[fa - fb][j] : 0.0;
    return stencil_sum(s, s.frames, fa, fb, j);
}

// Velocity-limit penalty residual of step s -> s+1 at joint j (0 when inside).
__device__ inline double velocity_excess(const Params& p, double v, int j, double* sign) {
    double e = fabs(v) - p.vmax[j];
    *sign = v >= 0.0 ? 1.0 : -1.0;
    return (e > 0.0 && p.w_vlim > 0.0) ? e : 0.0;
}

__device__ inline double inv_sqrt(double x) { return rsqrt(x); }
__device__ inline float inv_sqrt(float x) { return rsqrtf(x); }

// x . y over M entries, x in registers; two partial sums halve the chain.
__device__ inline real dot(const real (&x)[M], const real* y) {
    real even = 0, odd = 0;
#pragma unroll
    for (int c = 0; c < M; c += 2) {
        even += x[c] * y[c];
        if (c + 1 < M) odd += x[c + 1] * y[c + 1];
    }
    return even + odd;
}

__device__ inline unsigned team_mask() {
    if (TEAM == 32) return 0xffffffffu;
    unsigned lane = threadIdx.x % 32;
    return ((1u << TEAM) - 1u) << (lane / TEAM * TEAM);
}

// Skips every kernel of iterations after the one where all trajectories converged.
__device__ inline bool finished(const LmState& s, int iteration) {
    int d = *s.done;
    return d != 0 && d <= iteration;
}

// A non-positive pivot at row `row` of block block0 of trajectory b (the
// first report wins).
__device__ inline void report_pivot(const LmState& s, int b, long block0, int row, double pivot) {
    if (atomicCAS(s.error, 0, 1) == 0) {
        s.error[1] = b;
        s.error[2] = (int)(block0 * KFR + row / NDOF);
        s.error[3] = row % NDOF;
        *s.error_pivot = pivot;
    }
}

// Cholesky of an M x M block across a team, row t in registers (d: entries
// u <= t in, L's row t out below the diagonal): column c's pivot and
// multipliers come by shuffle, so a column costs one round of shuffles,
// not two barriers and a pass through shared memory. inv: every pivot's
// inverse square root (own_inv: row t's). Every thread sees each pivot, so
// the first bad one is known team-wide without a branch in the loop (a bad
// pivot makes all later ones NaN): its column is returned (-1 if none),
// its value in bad_pivot.
__device__ inline int team_cholesky(unsigned mask, int t, real (&d)[M], real (&inv)[M], real& own_inv,
                                    real& bad_pivot) {
    int bad = -1;
    own_inv = 0;
    bad_pivot = 0;
#pragma unroll
    for (int c = 0; c < M; ++c) {
        real dcc = __shfl_sync(mask, d[c], c, TEAM);
        inv[c] = inv_sqrt(dcc);
        own_inv = t == c ? inv[c] : own_inv;
        bool first_bad = !(dcc > 0) && bad < 0;
        bad = first_bad ? c : bad;
        bad_pivot = first_bad ? dcc : bad_pivot;
        real ltc = t > c ? d[c] * inv[c] : (real)0;
        if (t > c) d[c] = ltc;
#pragma unroll
        for (int r = c + 1; r < M; ++r) {
            real lrc = __shfl_sync(mask, ltc, r, TEAM);
            if (t >= r) d[r] -= ltc * lrc;
        }
    }
    return bad;
}

// ---- The damped band as every linear backend reads it: composed on the
// fly from the per-frame systems (the LM's level 0) or stored explicitly
// (SPIKE's reduced systems, tests).

struct Band {
    const real* ed;  // explicit D_i, column-major M x M per block, or null
    const real* el;  // explicit L_i = A(i + 1, i)
    const double* hf;
    const double* vstep;
    const double* lambda;  // damping of D's diagonal per trajectory, or null
    int batch, blocks;
};

// The LM damping of D's diagonal entries, (1 + lambda_b), or 1 without a
// damping vector: every kernel damps through this, as the CPU backends do
// through band::kernels::damp_diagonal.
__device__ inline double damping_factor(const Band& a, int b) { return a.lambda ? 1.0 + a.lambda[b] : 1.0; }

__device__ inline bool frame_free(const Params& p, int f) { return f < p.frames && !p.pinned[f]; }

// The composed band's per-frame data read straight from global memory
// (frame f of trajectory `index / frames`). The segment kernels read the
// same data through a shared-memory stage with this interface.
struct GlobalFrames {
    const Params& p;
    const Band& a;
    long index;
    __device__ double hf(int f, int e) const { return a.hf[(index + f) * NP + e]; }
    __device__ double vstep(int f, int j) const { return a.vstep[(index + f) * NDOF + j]; }
    __device__ bool free(int f) const { return frame_free(p, f); }
    __device__ const Params& stencils() const { return p; }
};

__device__ inline GlobalFrames global_frames(const Params& p, const Band& a, int b) {
    return GlobalFrames{p, a, (long)b * p.frames};
}

template <class Frames>
__device__ inline double composed_entry(const Params& p, const Frames& d, int fr, int fc, int jr, int jc) {
    if (jr != jc && fr != fc) return 0.0;
    double v = 0.0;
    if (fr == fc) {
        int r = max(jr, jc), c = min(jr, jc);
        v += d.hf(fr, r * (r + 1) / 2 + c);
    }
    if (jr == jc) {
        v += stencil_h(d.stencils(), fr, fc, jr);
        if (fr == fc) {
            v += d.vstep(fr, jr);
            if (fr > 0) v += d.vstep(fr - 1, jr);
        } else if (fc == fr + 1) {
            v -= d.vstep(fr, jr);
        } else if (fr == fc + 1) {
            v -= d.vstep(fc, jr);
        }
    }
    return v;
}

// D_i(t, u), damped.
template <class Frames>
__device__ inline real diag_entry(const Params& p, const Band& a, const Frames& d, int b, int i, int t, int u) {
    double v;
    if (a.ed) {
        v = a.ed[((long)b * a.blocks + i) * M * M + (long)u * M + t];
    } else {
        int fr = i * KFR + t / NDOF, fc = i * KFR + u / NDOF;
        if (!d.free(fr) || !d.free(fc))
            v = t == u ? 1.0 : 0.0;
        else
            v = composed_entry(p, d, fr, fc, t % NDOF, u % NDOF);
    }
    if (t == u && a.lambda) v *= damping_factor(a, b);
    return (real)v;
}

// L_i(t, u): row t of block i + 1, column u of block i.
template <class Frames>
__device__ inline real lower_entry(const Params& p, const Band& a, const Frames& d, int b, int i, int t, int u) {
    if (a.el) return a.el[((long)b * a.blocks + i) * M * M + (long)u * M + t];
    if (t % NDOF != u % NDOF) return 0;
    int fr = (i + 1) * KFR + t / NDOF, fc = i * KFR + u / NDOF;
    if (!d.free(fr) || !d.free(fc)) return 0;
    return (real)composed_entry(p, d, fr, fc, t % NDOF, u % NDOF);
}

// The composed band's coupling of frame fr to an earlier frame fc at joint
// j: the stencils' entry, less the velocity-limit step between neighbours.
template <class Frames>
__device__ inline double frame_coupling(const Frames& d, int fr, int fc, int j) {
    double c = stencil_h(d.stencils(), fr, fc, j);
    if (fc + 1 == fr) c -= d.vstep(fc, j);
    return c;
}

// Row t of a composed D_i added into `row` (entries u <= t, damped) and row
// t of a composed L_i into `out`: only the frame's own block and the same
// joint's smoothing couplings are nonzero, so these touch just those entries
// (what diag_entry / lower_entry give, term for term).
template <class Frames>
__device__ inline void composed_d_row(const Band& a, const Frames& d, int b, int i, int t, real* row) {
    const int lr = t / NDOF, jr = t % NDOF, fr = i * KFR + lr;
    const double damp = damping_factor(a, b);
    if (!d.free(fr)) {
        row[t] += (real)damp;
        return;
    }
    const int packed = jr * (jr + 1) / 2;
#pragma unroll
    for (int ju = 0; ju < NDOF - 1; ++ju)
        if (ju < jr) row[lr * NDOF + ju] += (real)d.hf(fr, packed + ju);
    double v = d.hf(fr, packed + jr) + stencil_h(d.stencils(), fr, fr, jr) + d.vstep(fr, jr);
    if (fr > 0) v += d.vstep(fr - 1, jr);
    row[t] += (real)(v * damp);
#pragma unroll
    for (int lc = 0; lc < KFR - 1; ++lc) {
        int fc = i * KFR + lc;
        if (lc < lr && d.free(fc)) row[lc * NDOF + jr] += (real)frame_coupling(d, fr, fc, jr);
    }
}

template <class Frames>
__device__ inline void composed_l_row(const Frames& d, int i, int t, real* out) {
    const int jr = t % NDOF, fr = (i + 1) * KFR + t / NDOF;
#pragma unroll
    for (int u = 0; u < M; ++u) out[u] = 0;
    if (!d.free(fr)) return;
#pragma unroll
    for (int lc = 0; lc < KFR; ++lc) {
        int fc = i * KFR + lc;
        if (d.free(fc)) out[lc * NDOF + jr] = (real)frame_coupling(d, fr, fc, jr);
    }
}

// Column t of a composed L_i into `out`: the same joint's couplings of
// block i's frame to block i + 1's frames.
template <class Frames>
__device__ inline void composed_l_col(const Frames& d, int i, int t, real* out) {
    const int jc = t % NDOF, fc = i * KFR + t / NDOF;
#pragma unroll
    for (int u = 0; u < M; ++u) out[u] = 0;
    if (!d.free(fc)) return;
#pragma unroll
    for (int lr = 0; lr < KFR; ++lr) {
        int fr = (i + 1) * KFR + lr;
        if (d.free(fr)) out[lr * NDOF + jc] = (real)frame_coupling(d, fr, fc, jc);
    }
}

__device__ inline real diag_entry(const Params& p, const Band& a, int b, int i, int t, int u) {
    return diag_entry(p, a, global_frames(p, a, b), b, i, t, u);
}

__device__ inline real lower_entry(const Params& p, const Band& a, int b, int i, int t, int u) {
    return lower_entry(p, a, global_frames(p, a, b), b, i, t, u);
}
