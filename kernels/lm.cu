// Whole-trajectory LM on the device: per-frame systems, trial evaluation,
// per-trajectory acceptance. Vectors use the band layout: trajectory b,
// frame f, joint j at b * dim + f * NDOF + j (dim = blocks * M, padded).

// Starts a solve: LM state per trajectory, no error, nothing converged.
extern "C" __global__ void lm_reset(LmState s, int batch, LmRule rule) {
    int b = blockIdx.x * blockDim.x + threadIdx.x;
    if (b == 0) {
        *s.done = 0;
        *s.why = 0;
        for (int i = 0; i < 4; ++i) s.error[i] = 0;
        *s.error_pivot = 0.0;
    }
    if (b >= batch) return;
    s.lambda[b] = rule.initial_damping;
    s.growth[b] = rule.growth_initial;
    s.converged[b] = 0;
    s.pending[b] = 0;
}

// One thread per padded frame: per-frame block, full gradient (frame and
// temporal terms), diag(H) and the active velocity-limit steps.
extern "C" __global__ void frame_systems(Params p, LmState s, int iteration, const double* q, double* hf,
                                         double* vstep, double* g, double* hdiag) {
    if (finished(s, iteration)) return;
    long tid = (long)blockIdx.x * blockDim.x + threadIdx.x;
    int padded = p.blocks * KFR;
    if (tid >= (long)p.batch * padded) return;
    int b = (int)(tid / padded), f = (int)(tid % padded);
    double* gf = g + (long)b * p.dim + (long)f * NDOF;
    double* hd = hdiag + (long)b * p.dim + (long)f * NDOF;
    long index = (long)b * p.frames + f;
    const double* qb = q + (long)b * p.frames * NDOF;
    double w2 = p.w_vlim * p.w_vlim;
    // One division: each f64 divide is a subroutine of dependent steps.
    double inv_dt = 1.0 / p.dt, vh = w2 * inv_dt * inv_dt;
    if (f < p.frames) {
        // Active velocity-limit steps f -> f+1, also from a pinned frame (its free neighbour keeps the term).
#pragma unroll
        for (int j = 0; j < NDOF; ++j) {
            double sign, e = 0.0;
            if (f + 1 < p.frames) e = velocity_excess(p, (qb[(f + 1) * NDOF + j] - qb[f * NDOF + j]) * inv_dt, j, &sign);
            vstep[index * NDOF + j] = e > 0.0 ? vh : 0.0;
        }
    }
    if (f >= p.frames || p.pinned[f]) {
        for (int j = 0; j < NDOF; ++j) {
            gf[j] = 0.0;
            hd[j] = 1.0;
        }
        if (f < p.frames)
            for (int e = 0; e < NP; ++e) hf[index * NP + e] = 0.0;
        return;
    }
    double qt[NDOF], h[NP], grad[NDOF];
#pragma unroll
    for (int j = 0; j < NDOF; ++j) qt[j] = qb[f * NDOF + j];
    frame_system(p, index, qt, h, grad);
#pragma unroll
    for (int e = 0; e < NP; ++e) hf[index * NP + e] = h[e];
    // The temporal terms read joint j of frames f - 3 .. f + 3 (stencils of
    // order <= 3): loaded together once, not one dependent load per term.
#pragma unroll
    for (int j = 0; j < NDOF; ++j) {
        double qw[7];
#pragma unroll
        for (int k = 0; k < 7; ++k) {
            int fr = f - 3 + k;
            qw[k] = fr >= 0 && fr < p.frames ? qb[fr * NDOF + j] : 0.0;
        }
        double gj = grad[j];
#pragma unroll
        for (int st = 0; st < NSTENCIL; ++st) {
            int o = p.order[st];
            // Windows s0 = f - k, oldest first.
#pragma unroll
            for (int k = 3; k >= 0; --k) {
                int s0 = f - k;
                if (k > o || s0 < 0 || s0 + o >= p.frames) continue;
                double r = 0.0;
#pragma unroll
                for (int a = 0; a <= 3; ++a)
                    if (a <= o) r += p.coeff[st][a] * qw[3 - k + a];
                gj += p.sw2[st][j] * p.coeff[st][k] * r;
            }
        }
        double hv = 0.0;
#pragma unroll
        for (int k = 1; k >= 0; --k) {
            int s0 = f - k;
            if (s0 < 0 || s0 + 1 >= p.frames) continue;
            double v = (qw[4 - k] - qw[3 - k]) * inv_dt, sign;
            double e = velocity_excess(p, v, j, &sign);
            if (e > 0.0) {
                double c = (k == 0 ? -sign : sign) * inv_dt;
                gj += w2 * c * e;
                hv += vh;
            }
        }
        // stencil_h(p, f, f, j) with the window offset k unrolled, so the
        // coefficients are read at fixed indices (in the same order).
        double hs = 0.0;
#pragma unroll
        for (int st = 0; st < NSTENCIL; ++st) {
            int o = p.order[st];
#pragma unroll
            for (int k = 3; k >= 0; --k)
                if (k <= o && f - k >= 0 && f - k + o < p.frames) hs += p.sw2[st][j] * p.coeff[st][k] * p.coeff[st][k];
        }
        gf[j] = gj;
        hd[j] = h[j * (j + 1) / 2 + j] + hs + hv;
    }
}

// Trial cost of q + scale delta (or q when delta is null), with g.delta and
// sum diag(H) delta^2, reduced per block into `partial` (3 per block). A
// scale below 1 is a shorter step along a rejected one: trajectories not
// trying one skip it. Grid: x over frames of one trajectory, y over
// trajectories. Two blocks per SM, as before the clearance terms grew its registers.
extern "C" __global__ void __launch_bounds__(256, 2) evaluate(Params p, LmState s, int iteration, const double* q, const double* delta,
                                    double scale, const double* g, const double* hdiag, double* partial) {
    if (finished(s, iteration)) return;
    int b = blockIdx.y;
    if (scale != 1.0 && !s.pending[b]) return;
    int f = blockIdx.x * blockDim.x + threadIdx.x;
    double cost = 0.0, gd = 0.0, hdd = 0.0;
    if (f < p.frames) {
        const double* qb = q + (long)b * p.frames * NDOF;
        const double* db = delta ? delta + (long)b * p.dim : nullptr;
        int span = 1;
        for (int st = 0; st < NSTENCIL; ++st) span = max(span, p.order[st]);
        double qt[4][NDOF];  // frames f .. f + span of the trial point
        for (int a = 0; a <= span && a < 4; ++a)
            for (int j = 0; j < NDOF; ++j) {
                int fa = min(f + a, p.frames - 1);
                // scale is 1 or a power of two: the product is exact, fused or not.
                qt[a][j] = qb[fa * NDOF + j] + (db ? scale * db[fa * NDOF + j] : 0.0);
            }
        long index = (long)b * p.frames + f;
        cost = frame_cost(p, index, qt[0]);
        double temporal = 0.0;
        for (int st = 0; st < NSTENCIL; ++st) {
            int o = p.order[st];
            if (f + o >= p.frames) continue;
            for (int j = 0; j < NDOF; ++j) {
                double r = 0.0;
                for (int a = 0; a <= o; ++a) r += p.coeff[st][a] * qt[a][j];
                temporal += p.sw2[st][j] * r * r;
            }
        }
        if (f + 1 < p.frames) {
            for (int j = 0; j < NDOF; ++j) {
                double sign, e = velocity_excess(p, (qt[1][j] - qt[0][j]) / p.dt, j, &sign);
                temporal += p.w_vlim * p.w_vlim * e * e;
            }
        }
        cost += 0.5 * temporal;
        if (db) {
            for (int j = 0; j < NDOF; ++j) {
                long i = (long)b * p.dim + (long)f * NDOF + j;
                gd += g[i] * delta[i];
                hdd += hdiag[i] * delta[i] * delta[i];
            }
        }
    }
    __shared__ double red[3][256];
    red[0][threadIdx.x] = cost;
    red[1][threadIdx.x] = gd;
    red[2][threadIdx.x] = hdd;
    __syncthreads();
    for (int w = blockDim.x / 2; w > 0; w /= 2) {
        if (threadIdx.x < w)
            for (int c = 0; c < 3; ++c) red[c][threadIdx.x] += red[c][threadIdx.x + w];
        __syncthreads();
    }
    if (threadIdx.x == 0) {
        long slot = ((long)b * gridDim.x + blockIdx.x) * 3;
        for (int c = 0; c < 3; ++c) partial[slot + c] = red[c][0];
    }
}

// Sums trajectory b's evaluate partials in a fixed order into red[c][0]
// (every thread of the block takes part).
__device__ void sum_partials(const double* partial, int b, int blocks_per_trajectory, double (*red)[256]) {
    double acc[3] = {0, 0, 0};
    for (int i = threadIdx.x; i < blocks_per_trajectory; i += blockDim.x)
        for (int c = 0; c < 3; ++c) acc[c] += partial[((long)b * blocks_per_trajectory + i) * 3 + c];
    for (int c = 0; c < 3; ++c) red[c][threadIdx.x] = acc[c];
    __syncthreads();
    for (int w = blockDim.x / 2; w > 0; w /= 2) {
        if (threadIdx.x < w)
            for (int c = 0; c < 3; ++c) red[c][threadIdx.x] += red[c][threadIdx.x + w];
        __syncthreads();
    }
}

// One block per trajectory: sums the partials in a fixed order, then
// either records the initial cost (iteration < 0) or makes the LM decision
// exactly as the CPU driver does.
extern "C" __global__ void accept(Params p, LmState s, int iteration, int iterations, LmRule rule,
                                  const double* partial, int blocks_per_trajectory) {
    if (iteration >= 0 && finished(s, iteration)) return;
    int b = blockIdx.x;
    __shared__ double red[3][256];
    sum_partials(partial, b, blocks_per_trajectory, red);
    if (threadIdx.x != 0) return;
    double trial = red[0][0];
    if (iteration < 0) {
        s.cost[b] = trial;
        s.cost_trace[b] = trial;
        return;
    }
    double lambda = s.lambda[b];
    s.damping[(long)iteration * p.batch + b] = lambda;
    double predicted = 0.5 * (-red[1][0] + lambda * red[2][0]);
    double actual = s.cost[b] - trial;
    double rho = actual / predicted;
    int ok = isfinite(trial) && predicted > 0.0 && rho > rule.accept_ratio;
    if (ok) {
        s.cost[b] = trial;
        s.converged[b] = rule.tolerance > 0.0 && actual <= rule.tolerance * trial;
        // t * t * t, not the CPU's powi(3): see levenberg_marquardt.
        double t = 2.0 * rho - 1.0;
        lambda *= fmax(1.0 - t * t * t, rule.shrink_floor);
        s.growth[b] = rule.growth_initial;
    } else if (rule.shortest_step < 1.0 && isfinite(trial) && predicted > 0.0) {
        // Shorter steps follow (backtrack); the damping grows only if they fail too.
        s.pending[b] = 1;
    } else {
        lambda *= s.growth[b];
        s.growth[b] *= rule.growth_factor;
    }
    s.lambda[b] = fmin(fmax(lambda, rule.lambda_min), rule.lambda_max);
    s.accepted[(long)iteration * p.batch + b] = ok;
    s.step[(long)iteration * p.batch + b] = ok ? 1.0 : 0.0;
    s.cost_trace[(long)(iteration + 1) * p.batch + b] = s.cost[b];
}

// One block per trajectory trying the fraction `scale` of its rejected step
// (evaluate ran at it): accepts it as the CPU driver does (the damping grown
// by 1 / scale, the growth kept, never counted as converged), or after the
// `last` fraction grows the damping as a rejection does.
extern "C" __global__ void backtrack(Params p, LmState s, int iteration, LmRule rule, double scale, int last,
                                     const double* partial, int blocks_per_trajectory) {
    if (finished(s, iteration)) return;
    int b = blockIdx.x;
    if (!s.pending[b]) return;
    __shared__ double red[3][256];
    sum_partials(partial, b, blocks_per_trajectory, red);
    if (threadIdx.x != 0) return;
    double trial = red[0][0], lambda = s.lambda[b];
    // predicted_decrease in solve/lm.rs, rounded step by step as there.
    double predicted = __dadd_rn(__dmul_rn(__dmul_rn(-scale, red[1][0]), __dadd_rn(1.0, -__dmul_rn(0.5, scale))),
                                 __dmul_rn(__dmul_rn(__dmul_rn(__dmul_rn(0.5, scale), scale), lambda), red[2][0]));
    double rho = (s.cost[b] - trial) / predicted;
    long at = (long)iteration * p.batch + b;
    if (isfinite(trial) && rho > rule.accept_ratio) {
        s.cost[b] = trial;
        s.lambda[b] = fmin(fmax(lambda / scale, rule.lambda_min), rule.lambda_max);
        s.converged[b] = 0;
        s.accepted[at] = 1;
        s.step[at] = scale;
        s.pending[b] = 0;
        s.cost_trace[(long)(iteration + 1) * p.batch + b] = trial;
    } else if (last) {
        s.lambda[b] = fmin(fmax(lambda * s.growth[b], rule.lambda_min), rule.lambda_max);
        s.growth[b] *= rule.growth_factor;
        s.pending[b] = 0;
    }
}

// Ends the solve after this iteration, as the CPU driver does, when every
// trajectory converged (why 1), or when every one not converged rejected a
// step taken at the largest damping (why 2).
extern "C" __global__ void converge_check(Params p, LmState s, int iteration, LmRule rule) {
    if (finished(s, iteration)) return;
    __shared__ int all, stalled, open;
    if (threadIdx.x == 0) all = 1, stalled = 1, open = 0;
    __syncthreads();
    for (int b = threadIdx.x; b < p.batch; b += blockDim.x) {
        long at = (long)iteration * p.batch + b;
        int converged = rule.tolerance > 0.0 && s.converged[b];
        if (!converged) atomicAnd(&all, 0), atomicOr(&open, 1);
        if (!converged && (s.accepted[at] || s.damping[at] < rule.lambda_max)) atomicAnd(&stalled, 0);
    }
    __syncthreads();
    if (threadIdx.x != 0) return;
    if (rule.tolerance > 0.0 && all) *s.done = iteration + 1, *s.why = 1;
    else if (stalled && open) *s.done = iteration + 1, *s.why = 2;
}

// q += delta for trajectories whose step was accepted.
extern "C" __global__ void apply_step(Params p, LmState s, int iteration, double* q, const double* delta) {
    int d = *s.done;
    if (d != 0 && d <= iteration) return;
    long tid = (long)blockIdx.x * blockDim.x + threadIdx.x;
    long per = (long)p.frames * NDOF;
    if (tid >= (long)p.batch * per) return;
    int b = (int)(tid / per);
    if (!s.accepted[(long)iteration * p.batch + b]) return;
    q[tid] += s.step[(long)iteration * p.batch + b] * delta[(long)b * p.dim + tid % per];
}

// The per-frame baseline: one thread per trajectory walks its frames in
// order, warm-started, exactly like the CPU's solve_frame.
__device__ bool chol_solve_small(double* a, const double* rhs, double* x) {
    // a: NDOF x NDOF row-major SPD (overwritten by its factor)
    for (int c = 0; c < NDOF; ++c) {
        double d = a[c * NDOF + c];
        for (int k = 0; k < c; ++k) d -= a[c * NDOF + k] * a[c * NDOF + k];
        if (!(d > 0.0)) return false;
        d = sqrt(d);
        a[c * NDOF + c] = d;
        for (int r = c + 1; r < NDOF; ++r) {
            double v = a[r * NDOF + c];
            for (int k = 0; k < c; ++k) v -= a[r * NDOF + k] * a[c * NDOF + k];
            a[r * NDOF + c] = v / d;
        }
    }
    double y[NDOF];
    for (int r = 0; r < NDOF; ++r) {
        double v = rhs[r];
        for (int k = 0; k < r; ++k) v -= a[r * NDOF + k] * y[k];
        y[r] = v / a[r * NDOF + r];
    }
    for (int r = NDOF - 1; r >= 0; --r) {
        double v = y[r];
        for (int k = r + 1; k < NDOF; ++k) v -= a[k * NDOF + r] * x[k];
        x[r] = v / a[r * NDOF + r];
    }
    return true;
}

__device__ double solve_frame_device(const Params& p, long index, double* q, int iterations, bool converge) {
    double lambda = 1e-3;
    double cost = frame_cost(p, index, q);
    for (int it = 0; it < iterations; ++it) {
        double h[NP], g[NDOF], a[NDOF * NDOF], step[NDOF], trial[NDOF], rhs[NDOF];
        frame_system(p, index, q, h, g);
        for (int r = 0; r < NDOF; ++r) {
            for (int c = 0; c <= r; ++c) {
                double v = h[r * (r + 1) / 2 + c];
                a[r * NDOF + c] = v;
                a[c * NDOF + r] = v;
            }
            a[r * NDOF + r] *= 1.0 + lambda;
            rhs[r] = -g[r];
        }
        if (!chol_solve_small(a, rhs, step)) {
            lambda *= 10.0;
            continue;
        }
        double norm = 0.0;
        for (int j = 0; j < NDOF; ++j) {
            trial[j] = q[j] + step[j];
            norm += step[j] * step[j];
        }
        double trial_cost = frame_cost(p, index, trial);
        if (isfinite(trial_cost) && trial_cost < cost) {
            double decrease = cost - trial_cost;
            for (int j = 0; j < NDOF; ++j) q[j] = trial[j];
            cost = trial_cost;
            lambda = fmax(lambda / 10.0, 1e-15);
            if (converge && (decrease <= 1e-14 * fmax(cost, 1e-300) || sqrt(norm) < 1e-12)) break;
        } else {
            lambda = fmin(lambda * 4.0, 1e9);
        }
    }
    return cost;
}

extern "C" __global__ void per_frame(Params p, const double* seed, int iterations_per_frame, double* q, double* cost) {
    int b = blockIdx.x * blockDim.x + threadIdx.x;
    if (b >= p.batch) return;
    double current[NDOF];
    for (int j = 0; j < NDOF; ++j) current[j] = seed[j];
    long base = (long)b * p.frames;
    double total = solve_frame_device(p, base, current, 500, true);
    for (int j = 0; j < NDOF; ++j) q[base * NDOF + j] = current[j];
    for (int f = 1; f < p.frames; ++f) {
        total += solve_frame_device(p, base + f, current, iterations_per_frame, false);
        for (int j = 0; j < NDOF; ++j) q[(base + f) * NDOF + j] = current[j];
    }
    cost[b] = total;
}

// Every frame's closest approaches up to `cap` (src/problem/approach.rs,
// what the verdict and clearance.png report): the smallest clearance and its
// pair, the pair deepest inside its margin and the map's value, each pair
// visited in order below what could still change them (Clearance::telling,
// take_in). One thread per frame of q (B*T*N).
struct Approach {
    double min, inside, map;
    int pair, inside_pair;  // -1: none
};

extern "C" __global__ void approaches(Params p, const double* q, double cap, Approach* out) {
    long index = (long)blockIdx.x * blockDim.x + threadIdx.x;
    if (index >= (long)p.batch * p.frames) return;
    Tool tool;
    Links links;
    forward(p, q + index * NDOF, tool, false, &links);
    Approach a{cap, 0.0, cap, -1, -1};
    auto telling = [&](int k) {
        const ClearancePair& pair = p.pairs[k];
        double map = pair.at_part ? fmin(a.map, pair.margin) : a.map;
        return fmin(fmax(fmax(a.min, map), pair.margin - a.inside), cap);
    };
    clearance_visit<false>(p, links, telling, [&](int k, double clearance, const double*) {
        const ClearancePair& pair = p.pairs[k];
        if (clearance < a.min) {
            a.min = clearance;
            a.pair = k;
        }
        if (pair.margin - clearance > a.inside) {
            a.inside = pair.margin - clearance;
            a.inside_pair = k;
        }
        // The tool head works at the part: it shows only inside its margin.
        if (!pair.at_part || clearance < pair.margin) a.map = fmin(a.map, clearance);
    });
    out[index] = a;
}
