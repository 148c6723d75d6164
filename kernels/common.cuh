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

// ---- Collision clearance records (src/solve/gpu/abi.rs, which documents
// them): the arm's capsules, the cell's objects and the checked pairs.
struct Capsule {
    int frame;  // 0: the base link (the mount), i + 1: the child of moving joint i
    int tool;
    double a[3], b[3];  // segment ends in that frame
    double radius;
};

#define OBSTACLE_PLANE 0
#define OBSTACLE_BOX 1
#define OBSTACLE_FIELD 2

struct Obstacle {
    int kind;
    int dims[3];     // field: nodes per axis
    double quat[4];  // box / field pose: nalgebra's unit quaternion (i, j, k, w)
    double trans[3];
    double normal[3], offset;  // plane: solid below normal . p = offset
    double half[3];            // box
    double origin[3], cell, error_m;  // field grid
    double solid_lo[3], solid_hi[3];  // field: a box holding the solid (the field's frame)
    const double* values;             // field node values, x fastest
};

#define OTHER_CAPSULE 0
#define OTHER_OBSTACLE 1

struct ClearancePair {
    int capsule, other_kind, other;
    int at_part;  // a tool capsule against the part (Clearance::works_at_part)
    double margin;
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
    // Collision clearance: 0 pairs without it (then none of it runs).
    int n_capsules, n_obstacles, n_pairs, golden_iterations;
    double w_collision;
    double mount_rot[9], mount_trans[3];  // frame 0 of the body, in the world
    const Capsule* capsules;
    const Obstacle* obstacles;
    const ClearancePair* pairs;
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
    double shortest_step;  // shortest fraction of a rejected step tried before lambda grows; 1: none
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
    double* step;        // iterations * B: the fraction of the step taken (0: rejected)
    int* pending;        // B: the full step was rejected, shorter ones are being tried
    int* why;            // why the solve ended at `done`: 1 converged, 2 the damping limit
};

struct Tool {
    double pos[3], axis[3];
    double jp[3][NDOF], ja[3][NDOF];
};

// Every moving frame of one configuration, for points fixed on links (as
// the CPU's BodyFrames): frame 0 is the mount, frame i + 1 the child of
// moving joint i after its motion; each joint's axis and origin.
struct Links {
    double rot[NDOF + 1][9];  // row-major
    double pos[NDOF + 1][3];
    double axes[NDOF][3], origins[NDOF][3];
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
// rotation, then the joint motion. With `jac`, the Jacobians too; with
// `links`, every link frame (the same numbers, copied on the way).
__device__ void forward(const Params& p, const double* q, Tool& tool, bool jac, Links* links = nullptr) {
    if (links) {
        for (int c = 0; c < 9; ++c) links->rot[0][c] = p.mount_rot[c];
        for (int c = 0; c < 3; ++c) links->pos[0][c] = p.mount_trans[c];
    }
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
        if (links) {
            for (int c = 0; c < 9; ++c) links->rot[i + 1][c] = r[c];
            for (int c = 0; c < 3; ++c) {
                links->pos[i + 1][c] = pos[c];
                links->axes[i][c] = axes[i][c];
                links->origins[i][c] = origins[i][c];
            }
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

// ---- Collision clearance, mirrored operation for operation (and in the
// same order, so that it rounds alike) from src/problem/clearance.rs
// (Clearance::visit, hinge, cost, add_system), src/part/obstacle.rs
// (Obstacle::approach_below, box_distance, golden_min, segment_segment),
// src/part/field.rs (DistanceField::value / value_gradient,
// segment_min_below) and BodyFrames::point / point_jacobian. Everything f64.

__device__ inline double dot3(const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

__device__ inline double norm3(const double* a) { return sqrt(dot3(a, a)); }

// nalgebra's UnitQuaternion * v: t = 2 (u x v), v' = t w + u x t + v, for
// q = (u, w) = (i, j, k, w); `inverse` rotates by the conjugate (-u, w).
__device__ inline void quat_rotate(const double* q, bool inverse, const double* v, double* out) {
    double u[3] = {q[0], q[1], q[2]}, t[3], c[3];
    if (inverse)
        for (int k = 0; k < 3; ++k) u[k] = -u[k];
    cross(u, v, t);
    for (int k = 0; k < 3; ++k) t[k] = t[k] * 2.0;
    cross(u, t, c);
    for (int k = 0; k < 3; ++k) out[k] = t[k] * q[3] + c[k] + v[k];
}

// Isometry3::inverse_transform_point: the world point x in the pose's frame.
__device__ inline void pose_inverse(const Obstacle& o, const double* x, double* out) {
    double d[3] = {x[0] - o.trans[0], x[1] - o.trans[1], x[2] - o.trans[2]};
    quat_rotate(o.quat, true, d, out);
}

// a + (b - a) s.
__device__ inline void along(const double* a, const double* b, double s, double* out) {
    for (int k = 0; k < 3; ++k) out[k] = a[k] + (b[k] - a[k]) * s;
}

// Rust's f64::clamp.
__device__ inline double clamp_to(double x, double lo, double hi) {
    if (x < lo) x = lo;
    if (x > hi) x = hi;
    return x;
}

// Signed distance from p to the box |x_i| <= half_i and its gradient (g may be null).
__device__ inline double box_distance(const double* p, const double* half, double* g) {
    double excess[3], outside[3];
    for (int k = 0; k < 3; ++k) {
        excess[k] = fabs(p[k]) - half[k];
        outside[k] = fmax(excess[k], 0.0);
    }
    double norm = norm3(outside);
    if (norm > 0.0) {
        if (g)
            for (int k = 0; k < 3; ++k) g[k] = outside[k] * copysign(1.0, p[k]) / norm;
        return norm;
    }
    int i = 0;  // nalgebra's imax: the first of the largest
    for (int k = 1; k < 3; ++k)
        if (excess[k] > excess[i]) i = k;
    if (g)
        for (int k = 0; k < 3; ++k) g[k] = k == i ? (p[i] < 0.0 ? -1.0 : 1.0) : 0.0;
    return excess[i];
}

// The box distance of la + (lb - la) s.
__device__ inline double box_along(const double* la, const double* lb, const double* half, double s) {
    double x[3];
    along(la, lb, s, x);
    return box_distance(x, half, nullptr);
}

// golden_min on [0, 1] of the box distance along la-lb: a fixed number of
// golden-section steps, then the bracket's midpoint or an end if lower.
__device__ inline double box_golden_min(const Params& p, const double* la, const double* lb, const double* half) {
    const double inv_phi = 0.6180339887498949;
    double lo = 0.0, hi = 1.0;
    const double start = lo, end = hi;
    double x1 = hi - inv_phi * (hi - lo), x2 = lo + inv_phi * (hi - lo);
    double f1 = box_along(la, lb, half, x1), f2 = box_along(la, lb, half, x2);
    for (int it = 0; it < p.golden_iterations; ++it) {
        if (f1 <= f2) {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - inv_phi * (hi - lo);
            f1 = box_along(la, lb, half, x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + inv_phi * (hi - lo);
            f2 = box_along(la, lb, half, x2);
        }
    }
    double best = 0.5 * (lo + hi), best_value = box_along(la, lb, half, best);
    const double ends[2] = {start, end};
    for (int e = 0; e < 2; ++e) {
        double v = box_along(la, lb, half, ends[e]);
        if (v < best_value) {
            best = ends[e];
            best_value = v;
        }
    }
    return best;
}

// DistanceField::value_gradient at x (the field's frame): trilinear in the
// grid, outside it the clamped point's value plus the distance to the grid
// box; the gradient of that same function (g may be null).
__device__ inline double field_value(const Obstacle& o, const double* x, double* g) {
    int base[3];
    double t[3], beyond[3];
    for (int a = 0; a < 3; ++a) {
        double r = x[a] - o.origin[a];
        double q = clamp_to(r, 0.0, (double)(o.dims[a] - 1) * o.cell);
        double u = q / o.cell;
        double cell_index = floor(u);  // NaN: 0, as Rust's `as usize`
        base[a] = cell_index >= 0.0 ? min((int)cell_index, o.dims[a] - 2) : 0;
        t[a] = u - (double)base[a];
        beyond[a] = r - q;
    }
    const long nx = o.dims[0], nxy = (long)o.dims[0] * o.dims[1];
    const double* v = o.values + (base[0] + nx * base[1] + nxy * base[2]);
#define FIELD_NODE(dx, dy, dz) v[(dx) + nx * (dy) + nxy * (dz)]
    const double c000 = FIELD_NODE(0, 0, 0), c100 = FIELD_NODE(1, 0, 0), c010 = FIELD_NODE(0, 1, 0),
                 c110 = FIELD_NODE(1, 1, 0), c001 = FIELD_NODE(0, 0, 1), c101 = FIELD_NODE(1, 0, 1),
                 c011 = FIELD_NODE(0, 1, 1), c111 = FIELD_NODE(1, 1, 1);
#undef FIELD_NODE
    const double tx = t[0], ty = t[1], tz = t[2];
    double c00 = c000 + tx * (c100 - c000), c10 = c010 + tx * (c110 - c010);
    double c01 = c001 + tx * (c101 - c001), c11 = c011 + tx * (c111 - c011);
    double c0 = c00 + ty * (c10 - c00), c1 = c01 + ty * (c11 - c01);
    double value = c0 + tz * (c1 - c0);
    double gap = norm3(beyond);
    if (g) {
        double dx0 = (c100 - c000) + ty * ((c110 - c010) - (c100 - c000));
        double dx1 = (c101 - c001) + ty * ((c111 - c011) - (c101 - c001));
        g[0] = (dx0 + tz * (dx1 - dx0)) / o.cell;
        g[1] = ((c10 - c00) + tz * ((c11 - c01) - (c10 - c00))) / o.cell;
        g[2] = (c1 - c0) / o.cell;
        for (int a = 0; a < 3; ++a)
            if (beyond[a] != 0.0) g[a] = 0.0;  // clamped axes: the interpolated part does not change
        if (gap > 0.0)
            for (int a = 0; a < 3; ++a) g[a] = g[a] + beyond[a] / gap;
    }
    return value + gap;
}

// DistanceField::segment_min_below of la-lb (the field's frame) and
// `threshold`: of n = max(2, ceil(|lb - la| / (2 cell)) + 1) evenly spaced
// samples (ends included), the first with the smallest value, among those
// below the threshold. A segment far from the solid's box reads no sample;
// samples that cannot be below the threshold are skipped (the field
// changes by at most 1 + sqrt 3 per metre). Returns the sample's parameter
// s, or -1 where none is below.
__device__ inline double field_segment_min_below(const Obstacle& o, const double* la, const double* lb,
                                                 double threshold) {
    double d[3], outside[3];
    for (int k = 0; k < 3; ++k) {
        d[k] = lb[k] - la[k];
        double mid = (la[k] + lb[k]) * 0.5;
        outside[k] = fmax(fmax(o.solid_lo[k] - mid, mid - o.solid_hi[k]), 0.0);
    }
    const double length = norm3(d);
    // Outside the solid's box the field is never below the distance to the box by more than
    // sqrt 3 / 2 cells (inside the box it can be: a negative threshold).
    const double apart = norm3(outside) - 0.5 * length;
    if (apart > 0.0 && apart - 0.8660254037844386 * o.cell >= threshold) return -1.0;
    double steps = ceil(length / (2.0 * o.cell));  // SAMPLE_CELLS = 2 cells apart
    long n = steps > 0.0 ? (long)fmin(steps, 1e15) + 1 : 1;  // Rust's saturating `as usize` (NaN: 0)
    if (n < 2) n = 2;
    const double last = (double)(n - 1), step = length / last;
    const double steepest = 1.0 + 1.7320508075688772;
    long best = -1;
    double best_value = 0.0;
    for (long i = 0; i < n;) {
        double x[3], s = (double)i / last;
        for (int k = 0; k < 3; ++k) x[k] = la[k] + d[k] * s;
        double v = field_value(o, x, nullptr);
        if (v < threshold) {
            if (best < 0 || v < best_value) {
                best = i;
                best_value = v;
            }
            i += 1;
        } else {
            if (!(step > 0.0)) break;  // the CPU's skip of infinity
            double skip = clamp_to((v - threshold) / (steepest * step), 0.0, (double)n);
            i += 1 + (skip >= 0.0 ? (long)skip : 0);  // truncation; NaN: 0
        }
    }
    return best < 0 ? -1.0 : (double)best / last;
}

// Obstacle::approach_below of segment a-b (world) and `threshold`: whether
// its closest approach comes below the threshold; if so its signed
// distance, the point and d value / d point there (world).
__device__ inline bool obstacle_approach_below(const Params& p, const Obstacle& o, const double* a, const double* b,
                                               double threshold, double* value, double* point, double* gradient) {
    if (o.kind == OBSTACLE_PLANE) {
        double va = dot3(o.normal, a) - o.offset, vb = dot3(o.normal, b) - o.offset;
        const bool at_b = vb < va;
        for (int k = 0; k < 3; ++k) {
            point[k] = at_b ? b[k] : a[k];
            gradient[k] = o.normal[k];
        }
        *value = at_b ? vb : va;
        return *value < threshold;
    }
    double la[3], lb[3], x[3], g[3], s;
    pose_inverse(o, a, la);
    pose_inverse(o, b, lb);
    if (o.kind == OBSTACLE_BOX) {
        // The box's distance changes by at most a metre per metre.
        double ab[3], centre[3];
        for (int k = 0; k < 3; ++k) {
            ab[k] = lb[k] - la[k];
            centre[k] = (la[k] + lb[k]) * 0.5;
        }
        double reach = 0.5 * norm3(ab);
        if (box_distance(centre, o.half, nullptr) - reach >= threshold) return false;
        s = box_golden_min(p, la, lb, o.half);
        along(la, lb, s, x);
        *value = box_distance(x, o.half, g);
    } else {
        s = field_segment_min_below(o, la, lb, threshold);
        if (s < 0.0) return false;
        for (int k = 0; k < 3; ++k) x[k] = la[k] + (lb[k] - la[k]) * s;
        *value = field_value(o, x, g);
    }
    along(a, b, s, point);
    quat_rotate(o.quat, false, g, gradient);
    return *value < threshold;
}

// segment_segment: the closest points' parameters (s, t) of p1-q1 and p2-q2
// (Ericson 5.1.9).
__device__ inline void segment_segment(const double* p1, const double* q1, const double* p2, const double* q2,
                                       double* s_out, double* t_out) {
    const double eps = 1e-18;
    double d1[3], d2[3], r[3];
    for (int k = 0; k < 3; ++k) {
        d1[k] = q1[k] - p1[k];
        d2[k] = q2[k] - p2[k];
        r[k] = p1[k] - p2[k];
    }
    double a = dot3(d1, d1), e = dot3(d2, d2), f = dot3(d2, r);
    *s_out = 0.0;
    *t_out = 0.0;
    if (a <= eps && e <= eps) return;
    if (a <= eps) {
        *t_out = clamp_to(f / e, 0.0, 1.0);
        return;
    }
    double c = dot3(d1, r);
    if (e <= eps) {
        *s_out = clamp_to(-c / a, 0.0, 1.0);
        return;
    }
    double b = dot3(d1, d2);
    double denom = a * e - b * b;
    double s = denom > eps * a * e ? clamp_to((b * f - c * e) / denom, 0.0, 1.0) : 0.0;
    double t = (b * s + f) / e;
    if (t < 0.0) {
        t = 0.0;
        s = clamp_to(-c / a, 0.0, 1.0);
    } else if (t > 1.0) {
        t = 1.0;
        s = clamp_to((b - c) / a, 0.0, 1.0);
    }
    *s_out = s;
    *t_out = t;
}

// BodyFrames::point: world position of `local`, fixed in moving frame `frame`.
__device__ inline void link_point(const Links& l, int frame, const double* local, double* out) {
    mat3_vec(l.rot[frame], local, out);
    for (int k = 0; k < 3; ++k) out[k] = out[k] + l.pos[frame][k];
}

// Column j of BodyFrames::point_jacobian(frame, at): d at / d q_j (zero
// for the joints at and after the frame).
__device__ inline void point_column(const Params& p, const Links& l, int frame, int j, const double* at,
                                    double* col) {
    if (j >= frame) {
        col[0] = col[1] = col[2] = 0.0;
    } else if (p.joint[j].revolute) {
        double arm[3] = {at[0] - l.origins[j][0], at[1] - l.origins[j][1], at[2] - l.origins[j][2]};
        cross(l.axes[j], arm, col);
    } else {
        for (int k = 0; k < 3; ++k) col[k] = l.axes[j][k];
    }
}

// The hinge h(d; m) and its slope.
__device__ inline double hinge(double d, double m, double* slope) {
    if (d >= m) {
        *slope = 0.0;
        return 0.0;
    }
    if (d >= 0.0) {
        *slope = (d - m) / m;
        return (d - m) * (d - m) / (2.0 * m);
    }
    *slope = -1.0;
    return 0.5 * m - d;
}

// Clearance::visit: f(pair, clearance, gradient[NDOF]) for every pair below
// its cutoff(pair), in pair order, with the gradient where GRADIENT (else
// null); pairs surely beyond are skipped at the cost of a bound. Each
// capsule's world ends are computed when a pair needs them.
template <bool GRADIENT, class C, class F>
__device__ inline void clearance_visit(const Params& p, const Links& l, C&& cutoff, F&& f) {
    for (int k = 0; k < p.n_pairs; ++k) {
        const ClearancePair pair = p.pairs[k];
        const Capsule& capsule = p.capsules[pair.capsule];
        double a[3], b[3];
        link_point(l, capsule.frame, capsule.a, a);
        link_point(l, capsule.frame, capsule.b, b);
        const double limit = cutoff(k);
        double clearance, gradient[NDOF];
        if (pair.other_kind == OTHER_OBSTACLE) {
            double value, point[3], n[3];
            if (!obstacle_approach_below(p, p.obstacles[pair.other], a, b, limit + capsule.radius, &value, point, n))
                continue;
            clearance = value - capsule.radius;
            if (clearance >= limit) continue;
            if (GRADIENT) {
#pragma unroll 1
                for (int j = 0; j < NDOF; ++j) {
                    double col[3];
                    point_column(p, l, capsule.frame, j, point, col);
                    gradient[j] = n[0] * col[0] + n[1] * col[1] + n[2] * col[2];
                }
            }
        } else {
            const Capsule& other = p.capsules[pair.other];
            double c[3], d[3], ab[3], cd[3], gap[3];
            link_point(l, other.frame, other.a, c);
            link_point(l, other.frame, other.b, d);
            // Both capsules' bounding spheres (centre, radius) apart by the margin.
            for (int e = 0; e < 3; ++e) {
                ab[e] = b[e] - a[e];
                cd[e] = d[e] - c[e];
                gap[e] = (a[e] + b[e]) * 0.5 - (c[e] + d[e]) * 0.5;
            }
            double reach = 0.5 * norm3(ab) + capsule.radius + (0.5 * norm3(cd) + other.radius) + limit;
            if (reach > 0.0 && dot3(gap, gap) >= reach * reach) continue;
            double s, t, pp[3], qq[3];
            segment_segment(a, b, c, d, &s, &t);
            along(a, b, s, pp);
            along(c, d, t, qq);
            for (int e = 0; e < 3; ++e) gap[e] = pp[e] - qq[e];
            const double distance = norm3(gap);
            clearance = distance - capsule.radius - other.radius;
            if (clearance >= limit) continue;
            if (GRADIENT) {
                // Coincident axes have no direction: any unit vector is a subgradient.
                double n[3];
                for (int e = 0; e < 3; ++e) n[e] = distance > 1e-12 ? gap[e] / distance : (e == 2 ? 1.0 : 0.0);
#pragma unroll 1
                for (int j = 0; j < NDOF; ++j) {
                    double cp[3], cq[3];
                    point_column(p, l, capsule.frame, j, pp, cp);
                    point_column(p, l, other.frame, j, qq, cq);
                    gradient[j] = n[0] * (cp[0] - cq[0]) + n[1] * (cp[1] - cq[1]) + n[2] * (cp[2] - cq[2]);
                }
            }
        }
        f(k, clearance, GRADIENT ? gradient : (const double*)nullptr);
    }
}

// Clearance::cost: 1/2 sum (w h)^2 of one configuration.
__device__ inline double clearance_cost(const Params& p, const Links& l) {
    double cost = 0.0;
    clearance_visit<false>(p, l, [&](int k) { return p.pairs[k].margin; }, [&](int k, double clearance, const double*) {
        double slope, h = hinge(clearance, p.pairs[k].margin, &slope);
        cost += 0.5 * p.w_collision * p.w_collision * h * h;
    });
    return cost;
}

// Clearance::add_system: row = h'(d) dd/dq; H += w^2 row^T row (lower-packed),
// g += w^2 h row^T.
__device__ inline void clearance_system(const Params& p, const Links& l, double* h, double* g) {
    const double w2 = p.w_collision * p.w_collision;
    clearance_visit<true>(p, l, [&](int k) { return p.pairs[k].margin; }, [&](int k, double clearance, const double* gradient) {
        double slope, value = hinge(clearance, p.pairs[k].margin, &slope);
        double row[NDOF];
#pragma unroll
        for (int j = 0; j < NDOF; ++j) row[j] = gradient[j] * slope;
        const double gv = w2 * value;
#pragma unroll
        for (int r = 0; r < NDOF; ++r) {
#pragma unroll
            for (int c = 0; c <= r; ++c) h[r * (r + 1) / 2 + c] += row[r] * row[c] * w2;
            g[r] += row[r] * gv;
        }
    });
}

// Per-frame cost (position, axis, limits, rest, clearance) of frame `index` at qt.
__device__ double frame_cost(const Params& p, long index, const double* qt) {
    Tool tool;
    double clearance = 0.0;
    if (p.n_pairs > 0) {
        Links links;
        forward(p, qt, tool, false, &links);
        clearance = clearance_cost(p, links);
    } else {
        forward(p, qt, tool, false);
    }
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
    return p.n_pairs > 0 ? 0.5 * cost + clearance : 0.5 * cost;
}

// Per-frame Gauss-Newton block (lower-packed, NP) and gradient at qt.
__device__ void frame_system(const Params& p, long index, const double* qt, double* h, double* g) {
    Tool tool;
    Links links;
    if (p.n_pairs > 0)
        forward(p, qt, tool, true, &links);
    else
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
    if (p.n_pairs > 0) clearance_system(p, links, h, g);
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

// y[c] and y[c + 1] (c even) of a row of the segment kernels' shared
// tiles, whose rows of M + 1 entries start 16-byte aligned when M + 1 is
// even: then one load, not two (fewer instructions in the walks' serial
// steps). Where c + 1 == M, y is ignored past y[c].
struct __align__(2 * sizeof(real)) real_pair {
    real x, y;
};

__device__ inline real_pair pair_at(const real* y, int c) {
#if (M + 1) % 2 == 0
    return *reinterpret_cast<const real_pair*>(y + c);
#else
    return {y[c], c + 1 < M ? y[c + 1] : (real)0};
#endif
}

// x . y over M entries, x in registers; two partial sums halve the chain.
__device__ inline real dot(const real (&x)[M], const real* y) {
    real even = 0, odd = 0;
#pragma unroll
    for (int c = 0; c < M; c += 2) {
        real_pair v = pair_at(y, c);
        even += x[c] * v.x;
        if (c + 1 < M) odd += x[c + 1] * v.y;
    }
    return even + odd;
}

// x . y and z . y in one pass over y (each load feeds two products), each
// summed as dot sums.
__device__ inline void dot_both(const real (&x)[M], const real (&z)[M], const real* y, real& xy, real& zy) {
    real xe = 0, xo = 0, ze = 0, zo = 0;
#pragma unroll
    for (int c = 0; c < M; c += 2) {
        real_pair v = pair_at(y, c);
        xe += x[c] * v.x;
        ze += z[c] * v.x;
        if (c + 1 < M) {
            xo += x[c + 1] * v.y;
            zo += z[c + 1] * v.y;
        }
    }
    xy = xe + xo;
    zy = ze + zo;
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
