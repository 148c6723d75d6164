// Runs frame_systems, evaluate and pcg (cg_fused, and the per-step cg_*
// kernels) on a problem (one trajectory, with its clearance records and
// distance fields) written by tests/kernel_emulation.rs and writes what the
// LM reads: the gradient, diag(H), the band composed by diag_entry /
// lower_entry (undamped), the cost, the clearance term alone (the pairs
// visited below their margins over all frames, and per frame its cost,
// block and gradient), every frame's approaches (the verdict's kernel),
// and both pcg solutions of the damped system
// (A + lambda diag A) x = -g, for the test to check against the CPU's.
// argv: input file, output file, damping lambda, and "pcg" or "systems"
// (frame_systems and evaluate only).
#include <cstdint>
#include <cstdio>
#include <cstring>

template <class T> static std::vector<T> take(FILE* f) {
    uint64_t n = 0;
    if (fread(&n, 8, 1, f) != 1) { fprintf(stderr, "short input\n"); exit(2); }
    std::vector<T> v(n);
    if (n && fread(v.data(), sizeof(T), n, f) != n) { fprintf(stderr, "short input\n"); exit(2); }
    return v;
}

template <class T> static void put(FILE* f, const std::vector<T>& v) {
    uint64_t n = v.size();
    fwrite(&n, 8, 1, f);
    fwrite(v.data(), sizeof(T), n, f);
}

int main(int argc, char** argv) {
    if (argc != 5) return 2;
    const double lambda = atof(argv[3]);
    const bool pcg = strcmp(argv[4], "pcg") == 0;
    FILE* in = fopen(argv[1], "rb");
    auto raw = take<unsigned char>(in);
    if (raw.size() != sizeof(Params)) { fprintf(stderr, "Params: %zu bytes from the host, %zu here\n", raw.size(), sizeof(Params)); return 2; }
    Params p;
    memcpy(&p, raw.data(), sizeof p);
    auto target_pos = take<double>(in), target_axis = take<double>(in), w_pos = take<double>(in), w_axis = take<double>(in);
    auto pinned = take<unsigned char>(in);
    auto q = take<double>(in);
    // Clearance: the records, each obstacle's field (-1: none), the fields.
    auto capsules = take<unsigned char>(in), obstacle_bytes = take<unsigned char>(in), pairs = take<unsigned char>(in);
    auto obstacle_field = take<int64_t>(in);
    const size_t n_fields = take<unsigned char>(in).size();
    std::vector<std::vector<double>> fields;
    for (size_t i = 0; i < n_fields; ++i) fields.push_back(take<double>(in));
    fclose(in);
    if (capsules.size() != p.n_capsules * sizeof(Capsule) || obstacle_bytes.size() != p.n_obstacles * sizeof(Obstacle) ||
        pairs.size() != p.n_pairs * sizeof(ClearancePair) || obstacle_field.size() != (size_t)p.n_obstacles) {
        fprintf(stderr, "clearance records: %zu / %zu / %zu bytes from the host for %d / %d / %d records of %zu / %zu / %zu\n",
                capsules.size(), obstacle_bytes.size(), pairs.size(), p.n_capsules, p.n_obstacles, p.n_pairs,
                sizeof(Capsule), sizeof(Obstacle), sizeof(ClearancePair));
        return 2;
    }
    std::vector<Obstacle> obstacles(p.n_obstacles);
    if (p.n_obstacles) memcpy(obstacles.data(), obstacle_bytes.data(), obstacle_bytes.size());
    for (int o = 0; o < p.n_obstacles; ++o)
        if (obstacle_field[o] >= 0) obstacles[o].values = fields.at(obstacle_field[o]).data();
    p.capsules = (const Capsule*)capsules.data();
    p.obstacles = obstacles.data();
    p.pairs = (const ClearancePair*)pairs.data();
    p.target_pos = target_pos.data(); p.target_axis = target_axis.data();
    p.w_pos = w_pos.data(); p.w_axis = w_axis.data(); p.pinned = pinned.data();
    const int batch = p.batch, frames = p.frames, blocks = p.blocks, dim = p.dim;
    if (batch != 1) { fprintf(stderr, "one trajectory only (the emulated grids are 1-D)\n"); return 2; }
    std::vector<double> hf((size_t)batch * frames * NP), vstep((size_t)batch * frames * NDOF);
    std::vector<double> g((size_t)batch * dim), hdiag((size_t)batch * dim);
    int done = 0;
    LmState s{};
    s.done = &done;
    const unsigned threads = 128, grid = (unsigned)((batch * blocks * KFR + threads - 1) / threads);
    launch(grid, threads, 32, [&] { frame_systems(p, s, 0, q.data(), hf.data(), vstep.data(), g.data(), hdiag.data()); });
    Band a{};
    a.hf = hf.data(); a.vstep = vstep.data(); a.batch = batch; a.blocks = blocks;
    std::vector<double> d((size_t)batch * blocks * M * M), l(d.size());
    for (int b = 0; b < batch; ++b)
        for (int i = 0; i < blocks; ++i)
            for (int u = 0; u < M; ++u)
                for (int t = 0; t < M; ++t) {
                    size_t e = ((size_t)b * blocks + i) * M * M + (size_t)u * M + t;
                    d[e] = diag_entry(p, a, b, i, t, u);
                    l[e] = i + 1 < blocks ? lower_entry(p, a, b, i, t, u) : 0.0;
                }
    const unsigned per = 256, eval_blocks = (unsigned)((frames + per - 1) / per);
    std::vector<double> partial(3 * eval_blocks), cost(1, 0.0);
    launch(eval_blocks, per, 32, [&] { evaluate(p, s, 0, q.data(), nullptr, 1.0, g.data(), hdiag.data(), partial.data()); });
    for (unsigned i = 0; i < eval_blocks; ++i) cost[0] += partial[3 * i];
    // The clearance term alone, per frame: the pairs the device visits (below
    // their margins), its cost, Gauss-Newton block (lower-packed) and gradient.
    std::vector<double> visited(1, 0.0), c_cost(frames, 0.0), c_h((size_t)frames * NP, 0.0), c_g((size_t)frames * NDOF, 0.0);
    for (int f = 0; f < frames && p.n_pairs > 0; ++f) {
        Tool tool;
        Links links;
        forward(p, q.data() + (size_t)f * NDOF, tool, false, &links);
        clearance_visit<false>(p, links, [&](int k) { return p.pairs[k].margin; }, [&](int, double, const double*) { visited[0] += 1.0; });
        c_cost[f] = clearance_cost(p, links);
        clearance_system(p, links, c_h.data() + (size_t)f * NP, c_g.data() + (size_t)f * NDOF);
    }
    // The verdict's approaches of every frame: min, inside, map, and the two pairs (-1: none).
    std::vector<Approach> found(frames);
    if (p.n_pairs > 0) {
        const unsigned agrid = (unsigned)((frames + 127) / 128);
        launch(agrid, 128, 32, [&] { approaches(p, q.data(), 0.1, found.data()); });
    }
    std::vector<double> approach_values;
    for (const Approach& a : found)
        for (double v : {a.min, a.inside, a.map, (double)a.pair, (double)a.inside_pair}) approach_values.push_back(v);
    if (!pcg) {
        FILE* out = fopen(argv[2], "wb");
        put(out, g); put(out, hdiag); put(out, d); put(out, l); put(out, cost); put(out, visited);
        put(out, c_cost); put(out, c_h); put(out, c_g); put(out, approach_values);
        fclose(out);
        return 0;
    }
    // pcg (one thread block per trajectory), run to a tight residual.
    // The host's test for cg_fused: the trajectory's blocks fit one thread block.
    if (blocks > CG_ROWS * CG_THREADS / M) { fprintf(stderr, "cg_fused: %d blocks, at most %d\n", blocks, CG_ROWS * CG_THREADS / M); return 2; }
    const size_t n = (size_t)batch * dim;
    std::vector<double> r(2 * n), z(n), dir(2 * n), ad(n), rows(ROW_NZ * n), x(n, 0.0), lam(1, lambda);
    std::vector<real> pc((size_t)batch * blocks * MP);
    std::vector<int> cg_iterations(batch, 0);
    Cg cg{};
    cg.pc = pc.data(); cg.rows = rows.data(); cg.r = r.data(); cg.z = z.data(); cg.dir = dir.data(); cg.ad = ad.data();
    cg.iterations = cg_iterations.data(); cg.max_iterations = 20000; cg.tolerance = 1e-11; cg.n = (long)n;
    int error[4] = {0, 0, 0, 0};
    double error_pivot = 0;
    s.error = error; s.error_pivot = &error_pivot;
    a.lambda = lam.data();
    launch(1, CG_THREADS, TEAM, [&] { cg_fused(p, s, 0, a, cg, g.data(), -1.0, x.data()); });
    if (error[0]) { fprintf(stderr, "pcg: not positive definite at frame %d joint %d\n", error[2], error[3]); return 1; }
    printf("cg_fused: %d CG steps, %d rows\n", cg_iterations[0], blocks * M);
    // Warm from half the answer: the start's scale (x.b / x.Ax) restores it,
    // so the solve needs no step.
    std::vector<double> warm(n);
    for (size_t e = 0; e < n; ++e) warm[e] = 0.5 * x[e];
    cg.tolerance = 1e-9;
    launch(1, CG_THREADS, TEAM, [&] { cg_fused(p, s, 0, a, cg, g.data(), -1.0, warm.data()); });
    std::vector<double> warm_steps(1, cg_iterations[0]);
    printf("cg_fused from half the answer: %d CG steps\n", cg_iterations[0]);
    cg.tolerance = 1e-11;
    // The same solve by the per-step kernels (long trajectories), launched as
    // the host does, until the trajectory stops.
    const unsigned rgrid = (unsigned)((blocks * M + per - 1) / per), tgrid = (unsigned)((blocks * TEAM + per - 1) / per);
    std::vector<double> x_steps(n, 0.0), cg_partial(3 * rgrid), rz(1), alpha(1), beta(1), target(1);
    std::vector<int> active(1), steps(1, 0);
    Cg c2 = cg;
    c2.partial = cg_partial.data(); c2.rz = rz.data(); c2.alpha = alpha.data(); c2.beta = beta.data();
    c2.target = target.data(); c2.active = active.data(); c2.iterations = steps.data(); c2.blocks_x = (int)rgrid;
    launch(rgrid, per, TEAM, [&] { cg_rows(p, s, 0, a, c2); });
    launch(tgrid, per, TEAM, [&] { cg_invert(p, s, 0, a, c2); });
    launch(rgrid, per, TEAM, [&] { cg_start(p, s, 0, a, c2, g.data(), -1.0, x_steps.data()); });
    launch(1, per, TEAM, [&] { cg_scale(s, 0, c2); });
    launch(rgrid, per, TEAM, [&] { cg_residual(s, 0, a, c2, g.data(), -1.0, x_steps.data()); });
    launch(1, per, TEAM, [&] { cg_init(s, 0, c2); });
    for (int k = 0; k < c2.max_iterations && active[0]; ++k) {
        launch(rgrid, per, TEAM, [&] { cg_matvec(p, s, 0, a, c2, k); });
        launch(1, per, TEAM, [&] { cg_alpha(s, 0, c2); });
        launch(rgrid, per, TEAM, [&] { cg_update(s, 0, a, c2, x_steps.data(), k); });
        launch(1, per, TEAM, [&] { cg_beta(s, 0, c2, k); });
    }
    printf("cg_* kernels: %d CG steps\n", steps[0]);
    FILE* out = fopen(argv[2], "wb");
    put(out, g); put(out, hdiag); put(out, d); put(out, l); put(out, cost); put(out, visited);
    put(out, c_cost); put(out, c_h); put(out, c_g); put(out, approach_values); put(out, x); put(out, x_steps); put(out, warm); put(out, warm_steps);
    fclose(out);
    return 0;
}
