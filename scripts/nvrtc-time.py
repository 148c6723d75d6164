#!/usr/bin/env python3
"""NVRTC's compile time per kernel module for the sample's specialization
(7 joints, 2 frames per block, 2 stencils, f64), with and without
--split-compile=0, one module at a time and the three side by side as the
registry compiles them. $NVRTC names libnvrtc; by default the CUDA toolkit's.
    scripts/nvrtc-time.py
"""
import ctypes
import glob
import os
import threading
import time

from kernel_source import MODULES, module_source

found = sorted(glob.glob("/usr/local/cuda*/lib64/libnvrtc.so*"))
nvrtc = ctypes.CDLL(os.environ.get("NVRTC") or (found[-1] if found else "libnvrtc.so"))


def compile_seconds(module, options):
    source = module_source(module)
    prog = ctypes.c_void_p()
    nvrtc.nvrtcCreateProgram(ctypes.byref(prog), source.encode(), f"{module}.cu".encode(), 0, None, None)
    args = [b"--gpu-architecture=sm_90", b"--std=c++17"] + [o.encode() for o in options]
    start = time.time()
    result = nvrtc.nvrtcCompileProgram(prog, len(args), (ctypes.c_char_p * len(args))(*args))
    seconds = time.time() - start
    nvrtc.nvrtcDestroyProgram(ctypes.byref(prog))
    if result != 0:
        raise SystemExit(f"{module}.cu: NVRTC error {result}")
    return seconds


def main():
    print(f"{os.cpu_count()} cores")
    for options in ([], ["--split-compile=0"]):
        label = " ".join(options) or "no options"
        alone = {m: compile_seconds(m, options) for m in MODULES}
        side = {}
        start = time.time()
        threads = [threading.Thread(target=lambda m=m: side.__setitem__(m, compile_seconds(m, options))) for m in MODULES]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        wall = time.time() - start
        print(f"{label}: alone " + ", ".join(f"{m} {s:.2f} s" for m, s in alone.items())
              + f"; side by side {wall:.2f} s (" + ", ".join(f"{m} {s:.2f}" for m, s in side.items()) + ")", flush=True)


main()
