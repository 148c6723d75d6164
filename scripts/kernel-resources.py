#!/usr/bin/env python3
"""Registers, spills and shared memory of every device kernel, on a machine
without a GPU: NVRTC compiles kernels/ exactly as the registry does (the same
prelude and sources) to PTX for sm_90, and ptxas reports each kernel's use.

Needs NVRTC and ptxas from NVIDIA's pip wheels, once:
    pip install --target "$CUDA_WHEELS" nvidia-cuda-nvrtc-cu12 nvidia-cuda-nvcc-cu12
    scripts/kernel-resources.py [NDOF KFR [STENCILS [f32]]]   (default: the sample, 7 2 2)
$CUDA_WHEELS defaults to /tmp/cu.
"""
import ctypes
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from kernel_source import MODULES, module_source

wheels = Path(os.environ.get("CUDA_WHEELS", "/tmp/cu")) / "nvidia"
nvrtc = ctypes.CDLL(str(wheels / "cuda_nvrtc/lib/libnvrtc.so.12"))
ptxas = wheels / "cuda_nvcc/bin/ptxas"


def compile_ptx(source, name):
    prog = ctypes.c_void_p()
    nvrtc.nvrtcCreateProgram(ctypes.byref(prog), source.encode(), name.encode(), 0, None, None)
    options = [b"--gpu-architecture=compute_90", b"--std=c++17"]
    result = nvrtc.nvrtcCompileProgram(prog, len(options), (ctypes.c_char_p * len(options))(*options))
    size = ctypes.c_size_t()
    nvrtc.nvrtcGetProgramLogSize(prog, ctypes.byref(size))
    log = ctypes.create_string_buffer(size.value)
    nvrtc.nvrtcGetProgramLog(prog, log)
    if result != 0:
        sys.exit(f"{name}: NVRTC failed\n{log.value.decode()}")
    nvrtc.nvrtcGetPTXSize(prog, ctypes.byref(size))
    ptx = ctypes.create_string_buffer(size.value)
    nvrtc.nvrtcGetPTX(prog, ptx)
    return ptx.value.decode()


def main():
    args = sys.argv[1:]
    ndof, kfr = (int(args[0]), int(args[1])) if len(args) >= 2 else (7, 2)
    stencils = int(args[2]) if len(args) >= 3 else 2
    single = len(args) >= 4 and args[3] == "f32"
    print(f"{'kernel':18} {'regs':>5} {'stack B':>8} {'spill B':>8} {'smem B':>7}")
    for module in MODULES:
        source = module_source(module, ndof, kfr, stencils, single)
        with tempfile.NamedTemporaryFile("w", suffix=".ptx") as f:
            f.write(compile_ptx(source, f"{module}.cu"))
            f.flush()
            info = subprocess.run([ptxas, "-arch=sm_90", "-v", "-o", "/dev/null", f.name],
                                  capture_output=True, text=True, check=True).stderr
        kernel, stack, spill = None, 0, 0
        for line in info.splitlines():
            if m := re.search(r"Compiling entry function '(\w+)'", line):
                kernel = m.group(1)
            elif m := re.search(r"(\d+) bytes stack frame, (\d+) bytes spill stores", line):
                stack, spill = int(m.group(1)), int(m.group(2))
            elif m := re.search(r"Used (\d+) registers", line):
                smem = re.search(r"(\d+) bytes smem", line)
                print(f"{kernel:18} {m.group(1):>5} {stack:>8} {spill:>8} {smem.group(1) if smem else 0:>7}")


main()
