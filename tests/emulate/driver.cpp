// Solves random composed bands (level 0 as the LM builds it: per-frame blocks,
// velocity steps, pins, stencils, damping) with the segment kernels, against
// a dense Cholesky of the matrix diag_entry / lower_entry describe.
#include <cstdio>
#include <random>
struct Rng { std::mt19937_64 g; double u(double a, double b) { return std::uniform_real_distribution<double>(a, b)(g); } };

static void dense_solve(int n, std::vector<double> A, std::vector<double> b, std::vector<double>& x) {
    for (int c = 0; c < n; ++c) {
        double d = A[c * n + c];
        for (int k = 0; k < c; ++k) d -= A[c * n + k] * A[c * n + k];
        d = std::sqrt(d); A[c * n + c] = d;
        for (int r = c + 1; r < n; ++r) { double v = A[r * n + c]; for (int k = 0; k < c; ++k) v -= A[r * n + k] * A[c * n + k]; A[r * n + c] = v / d; }
    }
    for (int i = 0; i < n; ++i) { double v = b[i]; for (int k = 0; k < i; ++k) v -= A[i * n + k] * b[k]; b[i] = v / A[i * n + i]; }
    for (int i = n - 1; i >= 0; --i) { double v = b[i]; for (int k = i + 1; k < n; ++k) v -= A[k * n + i] * b[k]; b[i] = v / A[i * n + i]; }
    x = b;
}

static double run_case(Rng& rng, int batch, int frames, int L0, int Ld) {
    int blocks = (frames + KFR - 1) / KFR, dim = blocks * M;
    Params p{};
    p.batch = batch; p.frames = frames; p.blocks = blocks; p.dim = dim; p.dt = 0.1;
    int orders[3] = {1, 2, 3};
    double cf[3][4] = {{-1, 1, 0, 0}, {1, -2, 1, 0}, {-1, 3, -3, 1}};
    for (int s = 0; s < 3; ++s) {
        p.order[s] = orders[s];
        for (int k = 0; k < 4; ++k) p.coeff[s][k] = cf[s][k] / std::pow(p.dt, orders[s]);
        for (int j = 0; j < NDOF; ++j) p.sw2[s][j] = rng.u(0.1, 2.0) * 1e-2;
    }
    std::vector<double> hf((size_t)batch * frames * NP), vstep((size_t)batch * frames * NDOF), lambda(batch);
    std::vector<unsigned char> pinned(frames);
    for (int f = 0; f < frames; ++f) pinned[f] = (f % 37 == 5) || f == frames - 1;
    for (int b = 0; b < batch; ++b) {
        lambda[b] = b % 2 ? 0.3 : 1e-3;
        for (int f = 0; f < frames; ++f) {
            double R[NDOF][NDOF];
            for (auto& r : R) for (auto& v : r) v = rng.u(-1, 1);
            for (int r = 0; r < NDOF; ++r)
                for (int c = 0; c <= r; ++c) {
                    double v = r == c ? 0.5 : 0.0;
                    for (int k = 0; k < NDOF; ++k) v += R[r][k] * R[c][k];
                    hf[((size_t)b * frames + f) * NP + r * (r + 1) / 2 + c] = v;
                }
            for (int j = 0; j < NDOF; ++j) vstep[((size_t)b * frames + f) * NDOF + j] = rng.u(0, 1) < 0.3 ? rng.u(0, 5) : 0.0;
        }
    }
    p.pinned = pinned.data();
    Band a{};
    a.hf = hf.data(); a.vstep = vstep.data(); a.lambda = lambda.data(); a.batch = batch; a.blocks = blocks;
    std::vector<double> rhs((size_t)batch * dim);
    for (auto& v : rhs) v = rng.u(-1, 1);
    // Reference.
    std::vector<double> expect(rhs.size());
    for (int b = 0; b < batch; ++b) {
        // The LM passes rhs = g with scale -1.
        std::vector<double> A((size_t)dim * dim, 0.0), bb(dim), x;
        for (int e = 0; e < dim; ++e) bb[e] = -rhs[(size_t)b * dim + e];
        for (int i = 0; i < blocks; ++i)
            for (int t = 0; t < M; ++t)
                for (int u = 0; u < M; ++u) {
                    A[(size_t)(i * M + t) * dim + i * M + u] = diag_entry(p, a, b, i, t, u);
                    if (i + 1 < blocks) {
                        double l = lower_entry(p, a, b, i, t, u);
                        A[(size_t)((i + 1) * M + t) * dim + i * M + u] = l;
                        A[(size_t)(i * M + u) * dim + (i + 1) * M + t] = l;
                    }
                }
        dense_solve(dim, A, bb, x);
        std::copy(x.begin(), x.end(), expect.begin() + (size_t)b * dim);
    }
    // Device pipeline, as Linear::new / record build it.
    int done = 0, err[4] = {0, 0, 0, 0};
    double pivot = 0;
    LmState st{};
    st.done = &done; st.error = err; st.error_pivot = &pivot;
    // Levels as segment_levels builds them; L0 = 0: direct (block Thomas from
    // both ends: two teams onto the middle block, then that block).
    struct Lv { int blocks, length, count; bool chain; std::vector<real> c, sr, sl, sc, ed, el, gt; std::vector<double> rr, rl, rhs, x, u; Segments sg; Band band; };
    std::vector<Lv> lv;
    const bool direct = L0 == 0;
    int lb = blocks, len = direct ? (blocks < 3 ? std::max(blocks, 1) : (blocks + 1) / 2) : L0;
    long scale = 1;
    while (true) {
        Lv l; l.blocks = lb; l.length = len; l.count = std::max(1, (lb + len - 1) / len);
        l.chain = direct || l.count == 1;
        l.c.resize((size_t)batch * lb * MP); l.sr.resize((size_t)batch * l.count * M * M); l.sl = l.sr; l.sc = l.sr;
        l.rr.resize((size_t)batch * l.count * M); l.rl = l.rr;
        if (l.chain) { l.gt.resize((size_t)batch * lb * M * M); l.u.resize((size_t)batch * lb * M); }
        l.sg = Segments{len, l.count, scale, l.c.data(), l.sr.data(), l.sl.data(), l.sc.data(), l.rr.data(), l.rl.data(), nullptr, nullptr};
        lv.push_back(std::move(l));
        if (lv.back().count == 1) break;
        scale *= len; lb = lv.back().count - 1; len = direct ? 1 : Ld;
    }
    for (size_t k = 0; k < lv.size(); ++k) {
        Lv& l = lv[k];
        l.sg.c = l.c.data(); l.sg.sr = l.sr.data(); l.sg.sl = l.sl.data(); l.sg.sc = l.sc.data(); l.sg.rr = l.rr.data(); l.sg.rl = l.rl.data();
        if (l.chain) { l.sg.gt = l.gt.data(); l.sg.u = l.u.data(); }
        if (k > 0) {
            l.ed.resize((size_t)batch * l.blocks * M * M); l.el = l.ed; l.rhs.resize((size_t)batch * l.blocks * M); l.x = l.rhs;
            l.band = Band{l.ed.data(), l.el.data(), nullptr, nullptr, nullptr, batch, l.blocks};
        } else {
            l.band = a;
        }
    }
    std::vector<double> x0(rhs.size());
    for (size_t k = 0; k < lv.size(); ++k) {
        Lv& l = lv[k];
        const double* r = k == 0 ? rhs.data() : l.rhs.data();
        double sc = k == 0 ? -1.0 : 1.0;
        int teams = batch * l.count;
        Band band = l.band; Segments sg = l.sg;
        launch((teams + TEAMS - 1) / TEAMS, TPB, TEAM, [&] {
            if (l.chain)
                factor_chain(p, st, 0, band, sg, r, sc);
            else
                factor_segments(p, st, 0, band, sg, r, sc);
        });
        if (k + 1 < lv.size()) {
            Lv& n = lv[k + 1];
            long entries = (long)batch * n.blocks * M * M;
            real* ed = n.ed.data(); real* el = n.el.data(); double* rn = n.rhs.data();
            launch((entries + 255) / 256, 256, 256, [&] { combine(st, 0, batch, sg, ed, el, rn); });
        }
    }
    for (int k = (int)lv.size() - 1; k >= 0; --k) {
        Lv& l = lv[k];
        const double* r = k == 0 ? rhs.data() : l.rhs.data();
        const double* xs = k + 1 < (int)lv.size() ? lv[k + 1].x.data() : nullptr;
        double* xo = k == 0 ? x0.data() : l.x.data();
        int teams = batch * l.count;
        Band band = l.band; Segments sg = l.sg;
        double sc = k == 0 ? -1.0 : 1.0;
        launch((teams + TEAMS - 1) / TEAMS, TPB, TEAM, [&] {
            if (l.chain)
                solve_chain(st, 0, band, sg, xs, xo);
            else
                solve_segments(p, st, 0, band, sg, r, sc, xs, xo);
        });
    }
    if (err[0]) { printf("pivot error reported: traj %d frame %d joint %d (%g)\n", err[1], err[2], err[3], pivot); return 1e9; }
    double e = 0, s = 0;
    for (size_t i = 0; i < expect.size(); ++i) { e = std::max(e, std::fabs(x0[i] - expect[i])); s = std::max(s, std::fabs(expect[i])); }
    return e / s;
}

int main() {
    Rng rng{std::mt19937_64(7)};
    double worst = 0;
    // L = 0: direct (a one-segment chain below 3 blocks, else two teams from both ends).
    int cases[][4] = {{1, 3, 16, 4}, {2, 9, 2, 2}, {1, 40, 3, 5}, {3, 131, 16, 4}, {2, 77, 4, 2}, {1, 250, 2, 3},
                      {2, 61, 0, 0}, {1, 4, 0, 0}, {2, 5, 0, 0}, {3, 14, 0, 0}};
    for (auto& c : cases) {
        double r = run_case(rng, c[0], c[1], c[2], c[3]);
        printf("B=%d frames=%d L=%d/%d: max error / max |x| = %.2e\n", c[0], c[1], c[2], c[3], r);
        worst = std::max(worst, r);
    }
    // f64 to rounding; an f32 band and factors to their precision.
    double tolerance = sizeof(real) == 8 ? 1e-10 : 1e-3;
    printf("worst %.2e (tolerance %.0e) -> %s\n", worst, tolerance, worst < tolerance ? "ok" : "FAILED");
    return worst < tolerance ? 0 : 1;
}
