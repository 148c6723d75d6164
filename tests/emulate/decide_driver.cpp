// Runs the LM's decision kernels (kernels/lm.cu: accept, backtrack,
// converge_check, apply_step) on a scripted iteration of three trajectories,
// with the evaluate partials given, and checks each against the rule as the
// CPU driver applies it (solve/lm.rs): 0 takes its whole step, 1 is rejected
// and takes half of it, 2 is rejected at every fraction and its damping grows
// only then; then a second iteration where every trajectory rejects at the
// largest damping (the damping-limit stop). Exits 1 on a mismatch.
#include <cstdio>

static int failures = 0;
static void expect(bool ok, const char* what) {
    if (!ok) { fprintf(stderr, "mismatch: %s\n", what); ++failures; }
}

int main() {
    const int B = 3, iterations = 2;
    Params p{};
    p.batch = B;
    p.frames = 1;
    p.dim = NDOF;
    LmRule rule{1e-4, 1.0 / 3.0, 2.0, 2.0, 1e-12, 1e12, 1e-4, 1e-4, 0.125};
    std::vector<double> cost(B, 10.0), lambda(B, 1e-3), growth(B, 2.0), trace((iterations + 1) * B, 10.0),
        damping(iterations * B), step(iterations * B), pivot(1);
    std::vector<int> converged(B), accepted(iterations * B), error(4), pending(B);
    int done = 0, why = 0;
    LmState s{cost.data(), lambda.data(), growth.data(), converged.data(), &done, trace.data(), damping.data(),
              accepted.data(), error.data(), pivot.data(), step.data(), pending.data(), &why};
    // g.delta = -2, delta^T D delta = 1: the whole step predicts 0.5 (2 + 1e-3) = 1.0005.
    auto partials = [&](double c0, double c1, double c2) {
        return std::vector<double>{c0, -2.0, 1.0, c1, -2.0, 1.0, c2, -2.0, 1.0};
    };
    auto predicted = [&](double a, double lam) {
        return __dadd_rn(__dmul_rn(__dmul_rn(-a, -2.0), __dadd_rn(1.0, -__dmul_rn(0.5, a))), __dmul_rn(__dmul_rn(__dmul_rn(__dmul_rn(0.5, a), a), lam), 1.0));
    };
    // Iteration 0: trajectory 0 accepts (rho 0.8), 1 and 2 see their cost rise.
    auto full = partials(10.0 - 0.8 * 1.0005, 11.0, 12.0);
    launch(B, 32, 32, [&] { accept(p, s, 0, iterations, rule, full.data(), 1); });
    double t = 2.0 * 0.8 - 1.0;
    expect(accepted[0] && step[0] == 1.0 && cost[0] == 10.0 - 0.8 * 1.0005, "0: the whole step");
    expect(fabs(lambda[0] - 1e-3 * fmax(1.0 - t * t * t, 1.0 / 3.0)) < 1e-18 && growth[0] == 2.0, "0: damping shrinks");
    expect(!accepted[1] && !accepted[2] && pending[1] && pending[2] && !pending[0], "1, 2: pending");
    expect(lambda[1] == 1e-3 && lambda[2] == 1e-3 && growth[1] == 2.0, "1, 2: damping deferred");
    const double fractions[3] = {0.5, 0.25, 0.125};
    for (int k = 0; k < 3; ++k) {
        double a = fractions[k];
        // Trajectory 1 takes half its step at half the predicted decrease; 2 never improves.
        auto part = partials(99.0, k == 0 ? 10.0 - 0.5 * predicted(a, 1e-3) : 99.0, 10.5);
        int last = k == 2;
        launch(B, 32, 32, [&] { backtrack(p, s, 0, rule, a, last, part.data(), 1); });
        if (k == 0) expect(accepted[1] && step[1] == 0.5 && !pending[1] && lambda[1] == 2e-3 && growth[1] == 2.0, "1: half its step, damping doubled, growth kept");
    }
    expect(cost[0] == 10.0 - 0.8 * 1.0005, "0: untouched by backtrack");
    expect(trace[B + 1] == cost[1] && cost[1] < 10.0 && !converged[1], "1: cost recorded, not converged");
    expect(!accepted[2] && step[2] == 0.0 && !pending[2] && lambda[2] == 2e-3 && growth[2] == 4.0, "2: rejected, damping grown once");
    launch(1, 32, 32, [&] { converge_check(p, s, 0, rule); });
    expect(done == 0, "iteration 0 ends nothing");
    std::vector<double> q(B * NDOF, 1.0), delta(B * NDOF, 0.5);
    launch(1, B * NDOF, 1, [&] { apply_step(p, s, 0, q.data(), delta.data()); });
    expect(q[0] == 1.5 && q[NDOF] == 1.25 && q[2 * NDOF] == 1.0, "apply_step takes the fraction");
    // Iteration 1 at the largest damping, every step and fraction rejected: the damping limit.
    for (int b = 0; b < B; ++b) lambda[b] = 1e12, pending[b] = 0;
    auto worse = partials(50.0, 50.0, 50.0);
    launch(B, 32, 32, [&] { accept(p, s, 1, iterations, rule, worse.data(), 1); });
    for (int k = 0; k < 3; ++k) launch(B, 32, 32, [&] { backtrack(p, s, 1, rule, fractions[k], k == 2, worse.data(), 1); });
    launch(1, 32, 32, [&] { converge_check(p, s, 1, rule); });
    expect(done == 2 && why == 2, "the damping-limit stop");
    printf("decision kernels: %d mismatches\n", failures);
    return failures ? 1 : 0;
}
