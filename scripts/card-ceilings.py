# The card's measured ceilings (METHOD.md): device-to-device copy bandwidth
# (bytes read + written) and the f64 matrix-product rate, through PyTorch.
import torch

def timed(fn, reps=10):
    for _ in range(3):
        fn()
    start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
    times = []
    for _ in range(reps):
        start.record()
        fn()
        end.record()
        torch.cuda.synchronize()
        times.append(start.elapsed_time(end) / 1e3)
    return sorted(times)[len(times) // 2]

x = torch.rand(2**28, dtype=torch.float64, device="cuda")
y = torch.empty_like(x)
t = timed(lambda: y.copy_(x))
print(f"copy bandwidth: {2 * x.numel() * 8 / t / 1e12:.2f} TB/s (2 GiB read + 2 GiB written in {t * 1e3:.2f} ms)")
n = 8192
a, b = torch.rand(n, n, dtype=torch.float64, device="cuda"), torch.rand(n, n, dtype=torch.float64, device="cuda")
t = timed(lambda: a @ b, reps=5)
print(f"f64 matrix product: {2 * n**3 / t / 1e12:.1f} TFLOP/s ({n}^3 in {t * 1e3:.1f} ms)")
