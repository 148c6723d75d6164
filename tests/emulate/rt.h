// CPU emulation of the CUDA features the kernels use: one std::thread per
// CUDA thread, blocks one after another, __syncwarp as a team barrier
// (__shfl_xor_sync: whole warps).
#include <algorithm>
#include <barrier>
#include <cmath>
#include <mutex>
#include <thread>
#include <vector>
#define __global__
#define __device__
#define __shared__ static
#define __launch_bounds__(...)
#define __align__(n) __attribute__((aligned(n)))
struct dim3 { unsigned x = 0, y = 0, z = 0; };
thread_local dim3 threadIdx, blockIdx;
dim3 blockDim, gridDim;
using std::isfinite; using std::sqrt; using std::fabs; using std::fmax; using std::fmin; using std::max; using std::min;
using std::floor; using std::ceil; using std::copysign;
inline double rsqrt(double x) { return 1.0 / std::sqrt(x); }
// Round-to-nearest arithmetic the device never fuses (the host does not fuse across calls in ISO C++).
inline double __dmul_rn(double a, double b) { return a * b; }
inline double __dadd_rn(double a, double b) { return a + b; }
inline float rsqrtf(float x) { return 1.0f / std::sqrt(x); }
inline void sincos(double a, double* s, double* c) { *s = std::sin(a); *c = std::cos(a); }
static std::barrier<>* g_block;
static std::vector<std::barrier<>*> g_team, g_warp;
static double g_slots[1024];
static int g_team_size = 32;
static std::mutex g_atomic;
inline void __syncthreads() { g_block->arrive_and_wait(); }
inline void __syncwarp(unsigned = 0xffffffffu) { g_team[threadIdx.x / g_team_size]->arrive_and_wait(); }
template <class T> T __shfl_sync(unsigned, T v, int src, int width) {
    int lane = threadIdx.x, base = lane / width * width;
    g_slots[lane] = (double)v;
    __syncwarp();
    T r = (T)g_slots[base + src];
    __syncwarp();
    return r;
}
template <class T> T __shfl_xor_sync(unsigned, T v, int mask) {
    int lane = threadIdx.x;
    g_slots[lane] = (double)v;
    g_warp[lane / 32]->arrive_and_wait();
    T r = (T)g_slots[lane ^ mask];
    g_warp[lane / 32]->arrive_and_wait();
    return r;
}
inline int atomicCAS(int* a, int cmp, int val) { std::lock_guard<std::mutex> l(g_atomic); int o = *a; if (o == cmp) *a = val; return o; }
inline int atomicAnd(int* a, int v) { std::lock_guard<std::mutex> l(g_atomic); int o = *a; *a &= v; return o; }
inline int atomicOr(int* a, int v) { std::lock_guard<std::mutex> l(g_atomic); int o = *a; *a |= v; return o; }
template <class F> void launch(unsigned grid, unsigned block, int team, F f) {
    gridDim = {grid, 1, 1}; blockDim = {block, 1, 1}; g_team_size = team;
    for (unsigned bx = 0; bx < grid; ++bx) {
        std::barrier<> blk(block);
        std::vector<std::barrier<>*> teams;
        std::vector<std::barrier<>*> warps;
        for (unsigned t = 0; t < block / team; ++t) teams.push_back(new std::barrier<>(team));
        for (unsigned w = 0; w < block / 32; ++w) warps.push_back(new std::barrier<>(32));
        g_block = &blk; g_team = teams; g_warp = warps;
        std::vector<std::thread> th;
        for (unsigned tx = 0; tx < block; ++tx) th.emplace_back([=] { threadIdx = {tx, 0, 0}; blockIdx = {bx, 0, 0}; f(); });
        for (auto& x : th) x.join();
        for (auto* b : teams) delete b;
        for (auto* b : warps) delete b;
    }
}
